# `make bench DATASET=...`: our pipeline and pyFM's on the pairs of a dataset in $(SHARED), every
# intermediate a file under out/bench/$(DATASET)/, then a summary table (markdown + JSON).
# Included by the Makefile. Safe with `make -j` (but per-stage times are only meaningful at -j1:
# parallel jobs share the 2 cores).
#
#   make bench                                   # faust_r_5k, PAIRS=5 pairs, with pyFM
#   make bench DATASET=tosca_r_5k_isometric PAIRS=all PYFM=0
#
# DATASET  faust_r_5k | tosca_r_5k_isometric | tosca_r_5k_nonisometric | faust_6890
# PAIRS    number of pairs, evenly spread over the dataset's list (scripts/bench_pairs.py); all
# PYFM     1: also run scripts/pyfm_pipeline.py (BLAS pinned and unpinned) on the same pairs
#
# Layout: shape/X.{L.npz,S.npz,wks.npy} (+ .time each: seconds of that stage for shape X),
# pair/A__B/{C0.npy,C.npy,p2p.npy,report.json} (+ solve/zoomout/eval .time; p2p.npy comes out of
# fm-zoomout --p2p-out, so its time is in zoomout.time),
# pair/A__B/pyfm_{p2p.npy,pinned.json,unpinned.json,report.json}, summary.{md,json}, curves.png.
# Shape 1 = A (first column of the pair list), shape 2 = B; p2p.npy is p2p_21 (B -> A), the
# error is measured on A.

DATASET ?= faust_r_5k
PAIRS ?= 5
PYFM ?= 1
K_EIGS ?= 100
N_DESCR ?= 100
K_SOLVE ?= 50
K_FINAL ?= 100
# Orientation term of fm-solve / pyFM fit: 1 = fm-solve's default when the meshes are known (and
# pyFM README's recommendation); W_ORIENT=0 gives pyFM fit's default energy.
W_ORIENT ?= 1
BENCH_BIN ?= $(BIN)
# Output root (e.g. BENCH_OUT=out/bench-orient for a run with other parameters: the rules do not
# track parameters, so use another root or remove the folder when changing them).
BENCH_OUT ?= out/bench
BD := $(BENCH_OUT)/$(DATASET)
DD := $(SHARED)/$(DATASET)
TIMED := scripts/timed.sh
PYFM_ENV := env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE

# The pair list is computed only when a bench goal is asked for.
ifneq ($(filter bench bench-pairs,$(MAKECMDGOALS)),)
BENCH_PAIRS := $(shell $(PY) scripts/bench_pairs.py $(SHARED) $(DATASET) $(PAIRS))
ifneq ($(.SHELLSTATUS),0)
$(error bench: no pair list for DATASET=$(DATASET))
endif
endif

pair_first = $(word 1,$(subst __, ,$(1)))
pair_second = $(word 2,$(subst __, ,$(1)))
ifeq ($(DATASET),faust_6890)
gt_args = identity
else
gt_args = $(DD)/corres/$(call pair_first,$(1)).vts $(DD)/corres/$(call pair_second,$(1)).vts
endif

BENCH_REPORTS := $(foreach p,$(BENCH_PAIRS),$(BD)/pair/$(p)/report.json)
ifeq ($(PYFM),1)
BENCH_REPORTS += $(foreach p,$(BENCH_PAIRS),$(BD)/pair/$(p)/pyfm_report.json)
endif

# Keep every intermediate (the chain of pattern rules would otherwise delete them). .PRECIOUS
# takes the target patterns of the rules themselves: a broader pattern such as $(BD)/pair/%
# matches no rule and keeps nothing. Not `.SECONDARY:` without prerequisites: that makes the
# per-pair reports secondary too, and a missing report is then never built when summary.md
# exists (e.g. a second run with more PAIRS).
.PRECIOUS: $(BD)/shape/%.L.npz $(BD)/shape/%.S.npz $(BD)/shape/%.wks.npy \
    $(BD)/pair/%/C0.npy $(BD)/pair/%/C.npy $(BD)/pair/%/p2p.npy $(BD)/pair/%/pyfm_p2p.npy
.DELETE_ON_ERROR:

.PHONY: bench bench-pairs
bench: build
ifeq ($(strip $(BENCH_PAIRS)),)
	@echo "bench: no pairs for DATASET=$(DATASET) (is $(DD) present?); skipped"
else
	@$(MAKE) --no-print-directory bench-pairs DATASET=$(DATASET) PAIRS=$(PAIRS) PYFM=$(PYFM)
	@cat $(BD)/summary.md
endif

bench-pairs: $(BD)/summary.md

$(BD)/summary.md: $(BENCH_REPORTS) scripts/bench_summary.py
	$(PY) scripts/bench_summary.py $(BD) --dataset $(DATASET) --bin $(BENCH_BIN) --pairs $(BENCH_PAIRS) \
	    --params "$(K_EIGS) eigenpairs, $(N_DESCR) WKS, solve k=$(K_SOLVE) w_orient=$(W_ORIENT), ZoomOut to $(K_FINAL)"

# Per-shape stages (shared by all pairs of that shape).
$(BD)/shape/%.L.npz: $(DD)/%.off
	@mkdir -p $(@D)
	$(TIMED) $@.time $(BENCH_BIN)/fm-laplace -q $< -o $@
$(BD)/shape/%.S.npz: $(BD)/shape/%.L.npz
	$(TIMED) $@.time $(BENCH_BIN)/fm-eigs -q $< -k $(K_EIGS) -o $@
$(BD)/shape/%.wks.npy: $(BD)/shape/%.S.npz
	$(TIMED) $@.time $(BENCH_BIN)/fm-descriptors -q $< --kind wks -n $(N_DESCR) --k $(K_EIGS) -o $@

.SECONDEXPANSION:
# Per-pair stages; the stem is A__B.
$(BD)/pair/%/C0.npy: $(BD)/shape/$$(call pair_first,$$*).S.npz $(BD)/shape/$$(call pair_second,$$*).S.npz \
                     $(BD)/shape/$$(call pair_first,$$*).wks.npy $(BD)/shape/$$(call pair_second,$$*).wks.npy
	@mkdir -p $(@D)
	$(TIMED) $(@D)/solve.time $(BENCH_BIN)/fm-solve -q $(word 1,$^) $(word 2,$^) --descr1 $(word 3,$^) --descr2 $(word 4,$^) \
	    -k $(K_SOLVE) --w-orient $(W_ORIENT) -o $@
# ZoomOut writes the point map of its final C too (--p2p-out, the exact map fm-p2p would give,
# searched with ZoomOut's own index): one rule with both targets, timed as the zoomout stage.
$(BD)/pair/%/C.npy $(BD)/pair/%/p2p.npy: $(BD)/pair/%/C0.npy $(BD)/shape/$$(call pair_first,$$*).S.npz $(BD)/shape/$$(call pair_second,$$*).S.npz
	$(TIMED) $(@D)/zoomout.time $(BENCH_BIN)/fm-zoomout -q $(word 2,$^) $(word 3,$^) $< --k-final $(K_FINAL) \
	    -o $(@D)/C.npy --p2p-out $(@D)/p2p.npy
$(BD)/pair/%/report.json: $(BD)/pair/%/p2p.npy
	$(TIMED) $(@D)/eval.time $(BENCH_BIN)/fm-eval -q $(DD)/$(call pair_first,$*).off $< --gt $(call gt_args,$*) \
	    --label fmtools -o $@

# pyFM on the same pair and parameters: pinned BLAS, then unpinned (which writes the map).
$(BD)/pair/%/pyfm_p2p.npy: $(DD)/$$(call pair_first,$$*).off $(DD)/$$(call pair_second,$$*).off scripts/pyfm_pipeline.py
	@mkdir -p $(@D)
	$(PYFM_ENV) OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) scripts/pyfm_pipeline.py $(word 1,$^) $(word 2,$^) \
	    --k-eigs $(K_EIGS) --n-descr $(N_DESCR) --k-solve $(K_SOLVE) --k-final $(K_FINAL) --w-orient $(W_ORIENT) \
	    --p2p $(@D)/pyfm_p2p_pinned.npy --times $(@D)/pyfm_pinned.json
	$(PYFM_ENV) -u OPENBLAS_NUM_THREADS -u OMP_NUM_THREADS $(PY) scripts/pyfm_pipeline.py $(word 1,$^) $(word 2,$^) \
	    --k-eigs $(K_EIGS) --n-descr $(N_DESCR) --k-solve $(K_SOLVE) --k-final $(K_FINAL) --w-orient $(W_ORIENT) \
	    --p2p $@ --times $(@D)/pyfm_unpinned.json
$(BD)/pair/%/pyfm_report.json: $(BD)/pair/%/pyfm_p2p.npy
	$(BENCH_BIN)/fm-eval -q $(DD)/$(call pair_first,$*).off $< --gt $(call gt_args,$*) --label pyFM -o $@

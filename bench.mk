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
# WALL     1: also time each pair end to end by the wall clock, as a user runs it: the whole pair
#          pipeline from the raw meshes in a fresh folder, `make -j2` over these same rules
#          (pair/A__B/wall.time, map evaluated in pair/A__B/wall_report.json)
# The wall-clock run also sets SHAPE_THREADS=1, PIPE_SOLVE=1 (fm-solve | fm-zoomout as one rule)
# and STAGE_TIMES=0 (no per-stage timing wrapper); see below.
#
# Layout: shape/X.{L.npz,S.npz,wks.npy} (+ .time each: seconds of that stage for shape X),
# pair/A__B/{C0.npy,C.npy,p2p.npy,report.json} (+ solve/zoomout/eval .time; p2p.npy comes out of
# fm-zoomout --p2p-out, so its time is in zoomout.time),
# pair/A__B/pyfm_{p2p.npy,pinned.json,unpinned.json,report.json}, summary.{md,json}, curves.png;
# pair/A__B/wall/ (the wall-clock run's own tree), wall.time, wall_report.json.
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
WALL ?= 1
# Threads of the per-shape tools (empty: all cores). The wall-clock run sets 1: its two shapes'
# chains (laplace, eigs, wks) then run side by side, one core each, which beats one shape after
# the other on two threads (FAUST_r, both chains: 0.21-0.28 s against 0.36-0.42 s; a single 5k
# mesh gains little from the second core).
SHAPE_THREADS ?=
shape_threads = $(if $(SHAPE_THREADS),--threads $(SHAPE_THREADS))
BENCH_BIN ?= $(BIN)
# Output root (e.g. BENCH_OUT=out/bench-orient for a run with other parameters: the rules do not
# track parameters, so use another root or remove the folder when changing them).
BENCH_OUT ?= out/bench
BD := $(BENCH_OUT)/$(DATASET)
DD := $(SHARED)/$(DATASET)
TIMED := scripts/timed.sh
# $(call stage_time,FILE) CMD: CMD timed into FILE. STAGE_TIMES=0 (the wall-clock run) runs CMD
# bare: the wrapper's shell, date and awk processes cost about 10 ms per stage.
STAGE_TIMES ?= 1
stage_time = $(if $(filter 1,$(STAGE_TIMES)),$(TIMED) $(1))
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

# Pair by pair (at -j1 make builds them in this order): ours, pyFM's and the wall-clock run of a
# pair close together in time, so that drifts of the machine's speed hit all three alike.
BENCH_REPORTS := $(foreach p,$(BENCH_PAIRS),$(BD)/pair/$(p)/report.json $(if $(filter 1,$(PYFM)),$(BD)/pair/$(p)/pyfm_report.json) \
    $(if $(filter 1,$(WALL)),$(BD)/pair/$(p)/wall_report.json))

# Keep every intermediate (the chain of pattern rules would otherwise delete them). .PRECIOUS
# takes the target patterns of the rules themselves: a broader pattern such as $(BD)/pair/%
# matches no rule and keeps nothing. Not `.SECONDARY:` without prerequisites: that makes the
# per-pair reports secondary too, and a missing report is then never built when summary.md
# exists (e.g. a second run with more PAIRS).
.PRECIOUS: $(BD)/shape/%.L.npz $(BD)/shape/%.S.npz $(BD)/shape/%.wks.npy \
    $(BD)/pair/%/C0.npy $(BD)/pair/%/C.npy $(BD)/pair/%/p2p.npy $(BD)/pair/%/pyfm_p2p.npy $(BD)/pair/%/wall.time
.DELETE_ON_ERROR:

.PHONY: bench bench-pairs
bench: build
ifeq ($(strip $(BENCH_PAIRS)),)
	@echo "bench: no pairs for DATASET=$(DATASET) (is $(DD) present?); skipped"
else
	@$(MAKE) --no-print-directory bench-pairs DATASET=$(DATASET) PAIRS=$(PAIRS) PYFM=$(PYFM) WALL=$(WALL)
	@cat $(BD)/summary.md
endif

bench-pairs: $(BD)/summary.md

$(BD)/summary.md: $(BENCH_REPORTS) scripts/bench_summary.py
	$(PY) scripts/bench_summary.py $(BD) --dataset $(DATASET) --bin $(BENCH_BIN) --pairs $(BENCH_PAIRS) \
	    --params "$(K_EIGS) eigenpairs, $(N_DESCR) WKS, solve k=$(K_SOLVE) w_orient=$(W_ORIENT), ZoomOut to $(K_FINAL)"

# Per-shape stages (shared by all pairs of that shape).
$(BD)/shape/%.L.npz: $(DD)/%.off
	@mkdir -p $(@D)
	$(call stage_time,$@.time) $(BENCH_BIN)/fm-laplace -q $(shape_threads) $< -o $@
$(BD)/shape/%.S.npz: $(BD)/shape/%.L.npz
	$(call stage_time,$@.time) $(BENCH_BIN)/fm-eigs -q $(shape_threads) $< -k $(K_EIGS) -o $@
$(BD)/shape/%.wks.npy: $(BD)/shape/%.S.npz
	$(call stage_time,$@.time) $(BENCH_BIN)/fm-descriptors -q $(shape_threads) $< --kind wks -n $(N_DESCR) --k $(K_EIGS) -o $@

.SECONDEXPANSION:
# Per-pair stages; the stem is A__B.
# The solve and ZoomOut commands, shared by both forms of the pair rules below:
# $(call solve_cmd,S1,S2,D1,D2) writes C0 to stdout; $(call zoomout_cmd,S1,S2,C0,C,P2P).
solve_cmd = $(BENCH_BIN)/fm-solve -q $(1) $(2) --descr1 $(3) --descr2 $(4) -k $(K_SOLVE) --w-orient $(W_ORIENT)
zoomout_cmd = $(BENCH_BIN)/fm-zoomout -q $(1) $(2) $(3) --k-final $(K_FINAL) -o $(4) --p2p-out $(5)
ifeq ($(PIPE_SOLVE),1)
# The pair's two stages as the README's pipe, fm-solve | fm-zoomout (C0.npy kept by tee):
# fm-zoomout reads the spectra and builds its search index while fm-solve computes C0. One
# time for both, in solve+zoomout.time (used by the wall-clock run).
$(BD)/pair/%/C0.npy $(BD)/pair/%/C.npy $(BD)/pair/%/p2p.npy &: \
        $(BD)/shape/$$(call pair_first,$$*).S.npz $(BD)/shape/$$(call pair_second,$$*).S.npz \
        $(BD)/shape/$$(call pair_first,$$*).wks.npy $(BD)/shape/$$(call pair_second,$$*).wks.npy
	@mkdir -p $(@D)
	$(call stage_time,$(@D)/solve+zoomout.time) bash -o pipefail -c '$(call solve_cmd,$(word 1,$^),$(word 2,$^),$(word 3,$^),$(word 4,$^)) \
	    | tee $(@D)/C0.npy | $(call zoomout_cmd,$(word 1,$^),$(word 2,$^),-,$(@D)/C.npy,$(@D)/p2p.npy)'
else
$(BD)/pair/%/C0.npy: $(BD)/shape/$$(call pair_first,$$*).S.npz $(BD)/shape/$$(call pair_second,$$*).S.npz \
                     $(BD)/shape/$$(call pair_first,$$*).wks.npy $(BD)/shape/$$(call pair_second,$$*).wks.npy
	@mkdir -p $(@D)
	$(call stage_time,$(@D)/solve.time) $(call solve_cmd,$(word 1,$^),$(word 2,$^),$(word 3,$^),$(word 4,$^)) -o $@
# ZoomOut writes the point map of its final C too (--p2p-out, the exact map fm-p2p would give,
# searched with ZoomOut's own index): one rule with both targets, timed as the zoomout stage.
$(BD)/pair/%/C.npy $(BD)/pair/%/p2p.npy: $(BD)/pair/%/C0.npy $(BD)/shape/$$(call pair_first,$$*).S.npz $(BD)/shape/$$(call pair_second,$$*).S.npz
	$(call stage_time,$(@D)/zoomout.time) $(call zoomout_cmd,$(word 2,$^),$(word 3,$^),$<,$(@D)/C.npy,$(@D)/p2p.npy)
endif
$(BD)/pair/%/report.json: $(BD)/pair/%/p2p.npy
	$(TIMED) $(@D)/eval.time $(BENCH_BIN)/fm-eval -q $(DD)/$(call pair_first,$*).off $< --gt $(call gt_args,$*) \
	    --label fmtools -o $@

# End to end by the wall clock: the pair's p2p built from the raw meshes in a fresh tree by a
# sub-make over these same rules with -j2, the per-shape tools on one thread each and solve and
# zoomout as a pipe (make's own start-up included), then evaluated. Run the
# bench itself at -j1, or this clock measures other jobs too.
$(BD)/pair/%/wall.time: $(DD)/$$(call pair_first,$$*).off $(DD)/$$(call pair_second,$$*).off
	@mkdir -p $(@D)
	rm -rf $(@D)/wall
	$(TIMED) $@ $(MAKE) -s --no-print-directory -j2 -f $(firstword $(MAKEFILE_LIST)) BENCH_OUT=$(@D)/wall DATASET=$(DATASET) \
	    SHARED=$(SHARED) BENCH_BIN=$(BENCH_BIN) SHAPE_THREADS=1 PIPE_SOLVE=1 STAGE_TIMES=0 K_EIGS=$(K_EIGS) N_DESCR=$(N_DESCR) K_SOLVE=$(K_SOLVE) \
	    K_FINAL=$(K_FINAL) W_ORIENT=$(W_ORIENT) $(@D)/wall/$(DATASET)/pair/$*/p2p.npy
$(BD)/pair/%/wall_report.json: $(BD)/pair/%/wall.time
	$(BENCH_BIN)/fm-eval -q $(DD)/$(call pair_first,$*).off $(@D)/wall/$(DATASET)/pair/$*/p2p.npy --gt $(call gt_args,$*) \
	    --label "fmtools (make -j2)" -o $@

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

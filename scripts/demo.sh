#!/usr/bin/env bash
# `make demo`: the whole functional-map pipeline on the FAUST_r pair bundled in the repo
# (data/faust_r/tr_reg_000 = shape 1, tr_reg_001 = shape 2), with pyFM-like parameters:
#   fm-laplace (cotan W, lumped mass) -> fm-eigs (K_EIGS=100 eigenpairs) -> fm-descriptors
#   (N_DESCR=100 WKS from the 100 eigenpairs) -> fm-solve (K_SOLVE=50, pyFM's default weights
#   plus fm-solve's default orientation term, W_ORIENT=1; W_ORIENT=0 is pyFM fit's default energy)
#   -> fm-zoomout (to K_FINAL=100, step 1; --p2p-out writes p2p_21 of the final map, the map
#   fm-p2p would give, searched with ZoomOut's own index)
#   -> fm-eval (geodesic error on shape 1 against the .vts ground truth)
#   -> fm-render --pair (the picture of the map: shape 1 coloured by its coordinates, shape 2
#   by the colours pulled through p2p_21) into $OUT/pair.png.
# Then fm-match, the same pipeline in one process with the flip-robust refinement (its default
# isometric preset), on the same pair and on tr_reg_000 <- tr_reg_013 (two subjects: the
# tool-by-tool pipeline maps that pair left-right flipped), with its time and error.
# The two shapes' per-shape chains (laplace, eigs, wks) run side by side, one thread each (as
# `make -j2` runs them in `make bench`): on 2 cores that beats one shape after the other on two
# threads. Prints the time of each stage, the wall-clock time of the whole pipeline and the mean
# geodesic error (x100). Needs only the repo.
# Environment: OUT (output folder, default out/demo), BIN (default target/release), K_EIGS,
# N_DESCR, K_SOLVE, K_FINAL, W_ORIENT.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release}
OUT=${OUT:-out/demo}
D=data/faust_r
A=tr_reg_000
B=tr_reg_001
K_EIGS=${K_EIGS:-100}
N_DESCR=${N_DESCR:-100}
K_SOLVE=${K_SOLVE:-50}
K_FINAL=${K_FINAL:-100}
W_ORIENT=${W_ORIENT:-1}

for t in fm-laplace fm-eigs fm-descriptors fm-solve fm-zoomout fm-eval fm-render fm-match; do
    [ -x "$BIN/$t" ] || { echo "demo: $BIN/$t missing: run 'cargo build --release' first" >&2; exit 1; }
done
[ -f "$D/$A.off" ] || { echo "demo: $D/$A.off missing" >&2; exit 1; }
mkdir -p "$OUT"
rm -f "$OUT"/*.time

run() { # run STAGE TAG CMD...: CMD, its start and end times (bash's clock, no extra process) in $OUT/STAGE.TAG.time
    local stage=$1 tag=$2 t0
    shift 2
    t0=$EPOCHREALTIME
    "$@"
    echo "$t0 $EPOCHREALTIME" >"$OUT/$stage.$tag.time"
}
shape_chain() { # the per-shape stages of shape $1, on one thread
    local s=$1
    run laplace "$s" "$BIN/fm-laplace" -q --threads 1 "$D/$s.off" -o "$OUT/$s.L.npz"
    run eigs "$s" "$BIN/fm-eigs" -q --threads 1 "$OUT/$s.L.npz" -k "$K_EIGS" -o "$OUT/$s.S.npz"
    run wks "$s" "$BIN/fm-descriptors" -q --threads 1 "$OUT/$s.S.npz" --kind wks -n "$N_DESCR" --k "$K_EIGS" -o "$OUT/$s.wks.npy"
}

t0=$EPOCHREALTIME
shape_chain $A &
pid_a=$!
shape_chain $B &
pid_b=$!
wait $pid_a || { echo "demo: the per-shape stages of $A failed" >&2; exit 1; }
wait $pid_b || { echo "demo: the per-shape stages of $B failed" >&2; exit 1; }
# fm-solve | fm-zoomout, the README's pipe (C12_50.npy kept by tee): fm-zoomout reads the spectra
# and builds its search index while fm-solve computes C12.
run solve+zoomout pair bash -o pipefail -c '"$1/fm-solve" -q "$2" "$3" --descr1 "$4" --descr2 "$5" -k "$6" --w-orient "$7" \
    | tee "$8" | "$1/fm-zoomout" -q "$2" "$3" - --k-final "$9" -o "${10}" --p2p-out "${11}"' solve_zoomout \
    "$BIN" "$OUT/$A.S.npz" "$OUT/$B.S.npz" "$OUT/$A.wks.npy" "$OUT/$B.wks.npy" "$K_SOLVE" "$W_ORIENT" "$OUT/C12_$K_SOLVE.npy" \
    "$K_FINAL" "$OUT/C12.npy" "$OUT/p2p_21.npy"
t1=$EPOCHREALTIME
echo "$t0 $t1" >"$OUT/pipeline_wall.time"
run eval pair "$BIN/fm-eval" -q "$D/$A.off" "$OUT/p2p_21.npy" --gt "$D/corres/$A.vts" "$D/corres/$B.vts" \
    --label "fmtools $A<-$B" -o "$OUT/report.json" --plot "$OUT/curve.png"
run render pair "$BIN/fm-render" -q --pair "$D/$A.off" "$D/$B.off" "$OUT/p2p_21.npy" --size 1000,500 -o "$OUT/pair.png"
# fm-match on the demo pair and on the two-subject pair, with the plain pipeline (its nonisometric
# preset: fm-solve | fm-zoomout in one process) on the latter for comparison.
C=tr_reg_013
match() { # match TAG MESH_B EXTRA...: fm-match A <- MESH_B, its time and error report
    local tag=$1 b=$2
    shift 2
    run "match-$tag" pair "$BIN/fm-match" -q "$D/$A.off" "$D/$b.off" "$@" -o "$OUT/p2p_21.$tag.npy" --report "$OUT/match.$tag.json"
    "$BIN/fm-eval" -q "$D/$A.off" "$OUT/p2p_21.$tag.npy" --gt "$D/corres/$A.vts" "$D/corres/$b.vts" -o "$OUT/report.$tag.json"
}
match ab $B
match ac $C
match ac-plain $C --preset nonisometric
"$BIN/fm-render" -q --pair "$D/$A.off" "$D/$C.off" "$OUT/p2p_21.ac.npy" --size 1000,500 -o "$OUT/pair_013.png"
"$BIN/fm-render" -q --pair "$D/$A.off" "$D/$C.off" "$OUT/p2p_21.ac-plain.npy" --size 1000,500 -o "$OUT/pair_013_plain.png"

python3 - "$OUT" "$K_EIGS" "$N_DESCR" "$K_SOLVE" "$K_FINAL" "$W_ORIENT" <<'PY'
import glob, json, os, sys
out = sys.argv[1]
ke, nd, ks, kf, wo = sys.argv[2:7]
stages = ["laplace", "eigs", "wks", "solve+zoomout", "eval"]


def seconds(f):
    a, b = open(f).read().split()
    return float(b) - float(a)


t = {s: sum(seconds(f) for f in glob.glob(os.path.join(out, s + ".*.time"))) for s in stages}
rep = json.load(open(os.path.join(out, "report.json")))
print(f"fmtools demo: data/faust_r tr_reg_000 (shape 1) <- tr_reg_001 (shape 2), {rep['n_pairs']} ground-truth pairs")
print(f"  parameters: {ke} eigenpairs, {nd} WKS, solve k={ks} (w_orient {wo}), ZoomOut {ks} -> {kf} step 1")
print(f"  (pyFM: preprocess(n_descr={nd}, k_process={ke}, k_descr={ke}); fit(K=({ks},{ks}), w_orient={wo}); zoomout_refine(nit={int(kf) - int(ks)}, step=1))")
note = {"laplace": "sum over both shapes, side by side", "eigs": "sum over both shapes, side by side",
        "wks": "sum over both shapes, side by side", "solve+zoomout": "fm-solve | fm-zoomout --p2p-out, p2p_21 included"}
for s in stages:
    print(f"  {s:<13} {t[s]:8.3f} s" + (f"   ({note[s]})" if s in note else ""))
pipe = sum(t[s] for s in stages if s != "eval")
wall = seconds(os.path.join(out, "pipeline_wall.time"))
print(f"  {'pipeline':<13} {wall:8.3f} s   wall clock, laplace .. zoomout and p2p ({pipe:.3f} s of stages one after the other)")
print(f"  mean geodesic error x100: {100 * rep['mean']:.3f}   (median {100 * rep['median']:.3f})")
print("fm-match (the same pipeline in one process, flip-robust refinement):")
match = {}
for tag, pair, what in [("ab", "tr_reg_000 <- tr_reg_001", "fm-match"), ("ac", "tr_reg_000 <- tr_reg_013", "fm-match"),
                        ("ac-plain", "tr_reg_000 <- tr_reg_013", "fm-match --preset nonisometric (the plain pipeline)")]:
    e = json.load(open(os.path.join(out, f"report.{tag}.json")))["mean"]
    s = seconds(os.path.join(out, f"match-{tag}.pair.time"))
    match[tag] = {"mean": e, "seconds": s}
    print(f"  {pair}: {what:<52} {s:6.2f} s   error x100 {100 * e:6.2f}")
json.dump({"times": t, "pipeline": pipe, "pipeline_wall": wall, "mean": rep["mean"], "median": rep["median"], "match": match},
          open(os.path.join(out, "demo.json"), "w"), indent=1)
print(f"  outputs in {out}/ (report.json, curve.png, pair.png, pair_013.png, pair_013_plain.png)")
PY
echo "  picture of the map: $OUT/pair.png"

#!/usr/bin/env bash
# `make demo`: the whole functional-map pipeline on the FAUST_r pair bundled in the repo
# (data/faust_r/tr_reg_000 = shape 1, tr_reg_001 = shape 2), with pyFM-like parameters:
#   fm-laplace (cotan W, lumped mass) -> fm-eigs (K_EIGS=100 eigenpairs) -> fm-descriptors
#   (N_DESCR=100 WKS from the 100 eigenpairs) -> fm-solve (K_SOLVE=50, pyFM's default weights
#   plus fm-solve's default orientation term, W_ORIENT=1; W_ORIENT=0 is pyFM fit's default energy)
#   -> fm-zoomout (to K_FINAL=100, step 1; --p2p-out writes p2p_21 of the final map, the map
#   fm-p2p would give, searched with ZoomOut's own index)
#   -> fm-eval (geodesic error on shape 1 against the .vts ground truth).
# Prints the time of each stage and the mean geodesic error (x100). Needs only the repo.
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
T=scripts/timed.sh

for t in fm-laplace fm-eigs fm-descriptors fm-solve fm-zoomout fm-eval; do
    [ -x "$BIN/$t" ] || { echo "demo: $BIN/$t missing: run 'cargo build --release' first" >&2; exit 1; }
done
[ -f "$D/$A.off" ] || { echo "demo: $D/$A.off missing" >&2; exit 1; }
mkdir -p "$OUT"
rm -f "$OUT"/*.time

run() { # run STAGE CMD...: time CMD into $OUT/STAGE.N.time (N counts calls of the same stage)
    local stage=$1 k=0
    shift
    while [ -e "$OUT/$stage.$k.time" ]; do k=$((k + 1)); done
    "$T" "$OUT/$stage.$k.time" "$@"
}

for s in $A $B; do run laplace "$BIN/fm-laplace" -q "$D/$s.off" -o "$OUT/$s.L.npz"; done
for s in $A $B; do run eigs "$BIN/fm-eigs" -q "$OUT/$s.L.npz" -k "$K_EIGS" -o "$OUT/$s.S.npz"; done
for s in $A $B; do run wks "$BIN/fm-descriptors" -q "$OUT/$s.S.npz" --kind wks -n "$N_DESCR" --k "$K_EIGS" -o "$OUT/$s.wks.npy"; done
run solve "$BIN/fm-solve" -q "$OUT/$A.S.npz" "$OUT/$B.S.npz" --descr1 "$OUT/$A.wks.npy" --descr2 "$OUT/$B.wks.npy" \
    -k "$K_SOLVE" --w-orient "$W_ORIENT" -o "$OUT/C12_$K_SOLVE.npy"
run zoomout "$BIN/fm-zoomout" -q "$OUT/$A.S.npz" "$OUT/$B.S.npz" "$OUT/C12_$K_SOLVE.npy" --k-final "$K_FINAL" \
    -o "$OUT/C12.npy" --p2p-out "$OUT/p2p_21.npy"
run eval "$BIN/fm-eval" -q "$D/$A.off" "$OUT/p2p_21.npy" --gt "$D/corres/$A.vts" "$D/corres/$B.vts" \
    --label "fmtools $A<-$B" -o "$OUT/report.json" --plot "$OUT/curve.png"

python3 - "$OUT" "$K_EIGS" "$N_DESCR" "$K_SOLVE" "$K_FINAL" "$W_ORIENT" <<'PY'
import glob, json, os, sys
out = sys.argv[1]
ke, nd, ks, kf, wo = sys.argv[2:7]
stages = ["laplace", "eigs", "wks", "solve", "zoomout", "eval"]
t = {s: sum(float(open(f).read()) for f in glob.glob(os.path.join(out, s + ".*.time"))) for s in stages}
rep = json.load(open(os.path.join(out, "report.json")))
print(f"fmtools demo: data/faust_r tr_reg_000 (shape 1) <- tr_reg_001 (shape 2), {rep['n_pairs']} ground-truth pairs")
print(f"  parameters: {ke} eigenpairs, {nd} WKS, solve k={ks} (w_orient {wo}), ZoomOut {ks} -> {kf} step 1")
print(f"  (pyFM: preprocess(n_descr={nd}, k_process={ke}, k_descr={ke}); fit(K=({ks},{ks}), w_orient={wo}); zoomout_refine(nit={int(kf) - int(ks)}, step=1))")
for s in stages:
    print(f"  {s:<8} {t[s]:8.3f} s" + ("   (with p2p_21: fm-zoomout --p2p-out)" if s == "zoomout" else ""))
pipe = sum(t[s] for s in stages if s != "eval")
print(f"  {'pipeline':<8} {pipe:8.3f} s   (laplace .. zoomout and p2p, both shapes)")
print(f"  mean geodesic error x100: {100 * rep['mean']:.3f}   (median {100 * rep['median']:.3f})")
json.dump({"times": t, "pipeline": pipe, "mean": rep["mean"], "median": rep["median"]},
          open(os.path.join(out, "demo.json"), "w"), indent=1)
print(f"  outputs in {out}/ (report.json, curve.png)")
PY

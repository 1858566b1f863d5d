#!/usr/bin/env bash
# The stages of a collection run, shared by workflows/collection.mk (make) and
# workflows/collection.smk (Snakemake) so that both run exactly the same commands:
#   collection.sh laplace MESH L.npz       per shape: fm-laplace
#   collection.sh eigs L.npz S.npz         per shape: fm-eigs
#   collection.sh wks S.npz WKS.npy        per shape: fm-descriptors (WKS)
#   collection.sh pair OUTDIR A B NPAIRS   per ordered pair: fm-solve | fm-zoomout
#   collection.sh network OUTDIR NAME...   fm-network over every pair's map
# Parameters from the environment (defaults for small, quick runs):
#   BIN (target/release), K_EIGS (60), N_DESCR (50), K_SOLVE (20), K_FINAL (40), K_NET (20),
#   THREADS (1 per job), NET_THREADS (0: all cores), NET_ARGS (extra fm-network options, e.g. "--weights icsm").
# Every output is written by the tools to a temporary file and renamed, so an interrupted run
# leaves no half-written target.
set -euo pipefail
BIN=${BIN:-target/release}
K_EIGS=${K_EIGS:-60}
N_DESCR=${N_DESCR:-50}
K_SOLVE=${K_SOLVE:-20}
K_FINAL=${K_FINAL:-40}
K_NET=${K_NET:-20}
THREADS=${THREADS:-1}
NET_ARGS=${NET_ARGS:-}
q=(-q --threads "$THREADS")
cmd=$1
shift
case "$cmd" in
laplace) # MESH OUT
    "$BIN/fm-laplace" "${q[@]}" "$1" -o "$2" ;;
eigs) # L.npz OUT
    "$BIN/fm-eigs" "${q[@]}" "$1" -k "$K_EIGS" -o "$2" ;;
wks) # S.npz OUT
    "$BIN/fm-descriptors" "${q[@]}" "$1" --kind wks -n "$N_DESCR" --k "$K_EIGS" -o "$2" ;;
pair) # OUTDIR A B NPAIRS: C_A->B (K_FINAL x K_FINAL) and p2p (for each vertex of B one of A)
    o=$1 a=$2 b=$3
    mkdir -p "$o/pairs"
    "$BIN/fm-solve" "${q[@]}" "$o/shapes/$a.S.npz" "$o/shapes/$b.S.npz" --descr1 "$o/shapes/$a.wks.npy" \
        --descr2 "$o/shapes/$b.wks.npy" -k "$K_SOLVE" \
        | "$BIN/fm-zoomout" "${q[@]}" "$o/shapes/$a.S.npz" "$o/shapes/$b.S.npz" - --k-final "$K_FINAL" \
            -o "$o/pairs/${a}__$b.C.npy" --p2p-out "$o/pairs/${a}__$b.p2p.npy"
    done=$(find "$o/pairs" -maxdepth 1 -name '*.p2p.npy' | wc -l)
    echo "collection: pairs $done/$4 ($a -> $b)" >&2 ;;
network) # OUTDIR NAME...: shapes.txt, edges.txt (every ordered pair), fm-network -> OUTDIR/network
    o=$1
    shift
    names=("$@")
    : >"$o/shapes.txt.tmp"
    : >"$o/edges.txt.tmp"
    for x in "${!names[@]}"; do
        echo "shapes/${names[$x]}.S.npz" >>"$o/shapes.txt.tmp"
        for y in "${!names[@]}"; do
            [ "$x" = "$y" ] || echo "$x $y pairs/${names[$x]}__${names[$y]}.C.npy" >>"$o/edges.txt.tmp"
        done
    done
    mv "$o/shapes.txt.tmp" "$o/shapes.txt"
    mv "$o/edges.txt.tmp" "$o/edges.txt"
    echo "collection: fm-network on ${#names[@]} shapes, $(wc -l <"$o/edges.txt") maps" >&2
    # shellcheck disable=SC2086
    "$BIN/fm-network" -q --threads "${NET_THREADS:-0}" --shapes "$o/shapes.txt" --edges "$o/edges.txt" -k "$K_NET" $NET_ARGS -o "$o/network" ;;
*)
    echo "collection.sh: unknown stage '$cmd'" >&2
    exit 2 ;;
esac

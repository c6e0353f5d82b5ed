#!/usr/bin/env bash
# Side by side: the planner sweep, the 50 s segment (bench_segment), one paper env step
# (bench_env) and the vector env's two-thread speed-up (bench_env --batch 4 --pair 1, unpinned
# and --pin auto) of an older revision against the working tree, binaries alternated ROUNDS
# times, one markdown table of min–median–max and the ratio of medians. A revision whose
# bench_env has no --pair (before the vector-env pairs) gets "n/a" in those rows.
#
#   bash benches/ab_compare.sh OLD_REV [ROUNDS]      (e.g. 5dace22 3; `make bench-ab OLD=…`)
#
# The old revision is built in a git worktree under target/ab (its own target directory);
# nothing else is touched. Run it on a quiet machine: the ratios are what it is for.
set -euo pipefail
old_rev=${1:?usage: benches/ab_compare.sh OLD_REV [ROUNDS]}
rounds=${2:-3}
root=$(git rev-parse --show-toplevel)
ab="$root/target/ab"
mkdir -p "$ab"
wt="$ab/old-$(git rev-parse --short "$old_rev")"
if [ ! -d "$wt" ]; then
    git worktree add --detach -q "$wt" "$old_rev"
fi
examples=(--example bench_segment --example bench_env)
(cd "$wt" && CARGO_TARGET_DIR="$ab/target-old" cargo build --release --locked -q -p env_core "${examples[@]}")
(cd "$root" && cargo build --release --locked -q -p env_core "${examples[@]}")
declare -A bin=([old]="$ab/target-old/release/examples" [new]="$root/target/release/examples")
out="$ab/runs"
rm -rf "$out" && mkdir -p "$out"
for r in $(seq 1 "$rounds"); do
    for side in old new; do
        "${bin[$side]}/bench_segment" --repeats 5 --generic-steps 1 --planner-repeats 5 --no-record \
            --out "$out/seg_${side}_$r.json" > "$out/seg_${side}_$r.txt" 2>&1
        "${bin[$side]}/bench_env" --steps 40 --warmup 2 --repeats 3 > "$out/env_${side}_$r.json"
        for pin in off auto; do
            vec_out="$out/vec_${pin}_${side}_$r.json"
            if [ "$side" = old ]; then
                # An old bench_env may predate --pair / --pin: its rows become n/a.
                "${bin[$side]}/bench_env" --batch 4 --pair 1 --steps 32 --warmup 1 --repeats 16 --pin "$pin" \
                    > "$vec_out" 2> /dev/null || rm -f "$vec_out"
            else
                "${bin[$side]}/bench_env" --batch 4 --pair 1 --steps 32 --warmup 1 --repeats 16 --pin "$pin" > "$vec_out"
            fi
        done
    done
done
python3 - "$out" "$rounds" "$old_rev" <<'PY'
import json, os, re, statistics as st, sys
out, rounds, old_rev = sys.argv[1], int(sys.argv[2]), sys.argv[3]
pat = re.compile(r"segment ([\d.]+) ms \(pre-drawn noise\).*planner sweep ([\d.]+) ms \(1 thread\), ([\d.]+) ms \(2 threads\)")
rows = {}
for side in ("old", "new"):
    cols = {"p1": [], "p2": [], "seg": [], "env": [], "vec_off": [], "vec_auto": []}
    for r in range(1, rounds + 1):
        m = pat.search(open(f"{out}/seg_{side}_{r}.txt").read())
        cols["seg"].append(float(m.group(1)))
        cols["p1"].append(float(m.group(2)))
        cols["p2"].append(float(m.group(3)))
        cols["env"].append(json.load(open(f"{out}/env_{side}_{r}.json"))["us_per_step"] / 1000)
        for pin in ("off", "auto"):
            path = f"{out}/vec_{pin}_{side}_{r}.json"
            if os.path.exists(path):
                # The median over the run's pairs of Batch(1) µs per env step / Batch(4)'s.
                cols[f"vec_{pin}"].append(json.load(open(path))["pair"]["speedup_min_median_max"][1])
    rows[side] = cols
fmt = lambda x, unit=" ms": f"{min(x):.2f}–{st.median(x):.2f}–{max(x):.2f}{unit}" if x else "n/a"
print(f"old = {old_rev}, new = working tree, {rounds} alternating rounds")
print("| case | old, min–median–max | new, min–median–max | new / old (medians) |")
print("|---|---|---|---|")
for key, name in (("p1", "planner sweep, 41 ρ, N = 5, 1 thread"), ("p2", "planner sweep, 2 threads"),
                  ("seg", "50 s segment (broad prior, pre-drawn noise)"), ("env", "env step, paper")):
    o, n = rows["old"][key], rows["new"][key]
    q = st.median(n) / st.median(o)
    print(f"| {name} | {fmt(o)} | {fmt(n)} | {q:.2f} ({1 / q:.1f}× faster) |")
for key, name in (("vec_off", "vector env, 4 envs / 1 env on 2 threads, unpinned (run medians)"),
                  ("vec_auto", "vector env, same, --pin auto")):
    o, n = rows["old"][key], rows["new"][key]
    q = f"{st.median(n) / st.median(o):.2f}" if o and n else "n/a"
    print(f"| {name} | {fmt(o, '×')} | {fmt(n, '×')} | {q} (speed-ups: higher is better) |")
PY

"""Summary of scripts/search-study.sh: seeds whose chosen action passes Table I's bar.

    python tests/python/search_study.py OUT OBJECT

For each seed folder OUT/seed-S/full-OBJECT/eval-OBJECT/scores.parquet (100 evaluation
trials), per block of 40 seeds (1-40, 41-80, ...), counts the seeds whose first 10 trials pass the bar (9/10; the screwdriver 5/10,
as Table I's 10-trial evaluation would) and the expected count, the sum over seeds of
P(Binomial(10, p) >= bar) with p the action's rate over all its trials, which leaves out the
10-trial evaluation's own luck. Writes OUT/results.json (seed: [first-10 successes, rate]).
"""

import json
import math
import sys
from pathlib import Path

import polars as pl


def pass_probability(p: float, bar: int, n: int = 10) -> float:
    return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(bar, n + 1))


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    out, obj = Path(sys.argv[1]), sys.argv[2]
    bar = 5 if obj == "screwdriver" else 9
    results: dict[int, tuple[int, float]] = {}
    for seed_dir in out.glob("seed-*"):
        scores = seed_dir / f"full-{obj}" / f"eval-{obj}" / "scores.parquet"
        if not scores.is_file():
            continue
        success = pl.read_parquet(scores).sort("candidate")["success"].to_list()
        seed = int(seed_dir.name.removeprefix("seed-"))
        results[seed] = (sum(success[:10]), sum(success) / len(success))
    if not results:
        sys.exit(f"error: no evaluation under {out}/seed-*/full-{obj}/eval-{obj}/")
    line = [f"{out.name} {obj}"]
    blocks = sorted({(s - 1) // 40 for s in results})
    for lo, hi in [(40 * b + 1, 40 * b + 40) for b in blocks]:
        v = [results[s] for s in range(lo, hi + 1) if s in results]
        if v:
            passing = sum(k >= bar for k, _ in v)
            expected = sum(pass_probability(p, bar) for _, p in v)
            line.append(f"seeds {lo}-{hi}: {passing}/{len(v)} pass, {expected:.1f} expected")
    print("   ".join(line))
    (out / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

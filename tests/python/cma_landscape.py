"""Probes whether the simulated rig's landscape is solvable the paper's way, and how often the
campaign protocol hands over an action that passes an evaluation: pycma (population 13), one
trial per candidate, on ground-truth success and a reward from the ground truth: by default
the camera's reward modelled from the true poses (`seen_reward`, recorder/sim/src/seen.rs:
rotation over the frames with enough of the object in the fingertip box, a dropped object's
last frames in it included, minus the fraction of frames without), which matches the
camera-scored loop's reward within 0.03 (sd) on 1,521 of its trials; REWARD=held for the
rotation until the drop minus the fraction of the trial after it.
Development aid: the real loop scores trials from the camera (softspin campaign).

Per run it reports the evaluation (10 fresh trials, rig seeds from 7,000,000) of
  - the best-rewarded trial's action and the final CMA-ES mean after GENS generations, and
  - the action `softspin campaign --confirm` chooses after GENS - 1 generations and one
    generation of confirmation trials (analysis/src/optimize/confirm.rs, mirrored here): the three
    candidates ranked first by success, kernel-smoothed success and reward, four trials each,
    and the CMA-ES mean once; the best success rate by Laplace's rule, then more trials, then
    mean reward.
The last line is the share of runs whose chosen action passes 9/10.

Usage: .venv/bin/python tests/python/cma_landscape.py OBJECT [full|sd] [RUNS] [GENS]
Environment: REWARD (`seen`, the default, or `held`), INIT (initial action, 8 comma-separated values), SIGMA0 (default 0.05), STDS
(per-coordinate multipliers of SIGMA0, 8 comma-separated values, pycma's CMA_stds: e.g. a
larger step for the grasp offset, whose scale differs from the servos'), CONFIRM (candidates
re-tried besides the mean: 3 gives 4 trials each and the mean 1, as softspin did before issue
21; any other K shares the 13 trials evenly, the remainder to the mean; `race`: the mean and
the top 3 two trials each, the two leading two more, the leader one more), POP (candidates per
generation, default 13), REPS (trials per candidate, their mean reward told) and UH=1
(UH-CMA-ES: two candidates of each generation re-tried, the step grown when the noise hides
their ranking; use POP=11 for 13 trials a generation), PROTOCOL=paper (the paper's for the brush
and the screwdriver: stop after the first generation with a success and hand over the first
success; without one, the confirmation as usual), OPTS (more pycma options as JSON, e.g.
'{"CMA_rankmu": 2}'), BONUS (the success label's bonus in the fitness told), GROW (the step's
factor each generation while no trial has succeeded), SHRINK (the step's factor, once, after
the first generation with a success: softspin's --narrow-at-first-success) and SEED0 (the first
run's seed, default 1)."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore")
import cma  # noqa: E402

BENCH = "target/release/softspin-record-bench"
LO = np.array([-20.0] * 6 + [0.0, -40.0])
HI = np.array([20.0] * 6 + [0.5, 40.0])
INITIAL = np.array([float(v) for v in os.environ.get("INIT", "-12,0,12,0,0,0,0.25,0").split(",")])
BANDWIDTH = 0.1
BONUS = float(os.environ.get("BONUS", "0"))
GROW = float(os.environ.get("GROW", "1"))
SHRINK = float(os.environ.get("SHRINK", "1"))
RECENTRE = os.environ.get("RECENTRE") == "1"
RESTART_AT = int(os.environ.get("RESTART_AT", "0"))
SEEN = os.environ.get("REWARD", "seen") == "seen"


def to_action(u, space):
    v = LO + np.clip(u, 0, 1) * (HI - LO)
    g = float(v[7]) if space == "full" else 0.0
    return {"servo_deltas_deg": [float(x) for x in v[:6]], "catch_delay_secs": float(v[6]),
            "grasp_offset_mm": g}


def evaluate(obj, actions, seed):
    lines = "\n".join(json.dumps(a) for a in actions) + "\n"
    out = subprocess.run([BENCH, "ground-truth", obj, str(seed)], input=lines, capture_output=True,
                         text=True, check=True).stdout
    rows = [json.loads(line) for line in out.splitlines()]
    if SEEN:
        # What the camera's scoring would give: its reward, and "held throughout" as its
        # p_fall of 0.
        for q in rows:
            q["reward"], q["dropped"] = q["seen_reward"], q["seen_p_fall"] > 0
    return rows


def wins(obj, action, n=10):
    return sum(r["success"] for r in evaluate(obj, [action] * n, 7_000_000))


def chosen_by_confirmation(obj, space, xs, rewards, successes, mean, seed):
    x = np.array(xs)
    s = np.array(successes, float)
    r = np.array(rewards)
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    w = np.exp(-d2 / (2 * BANDWIDTH ** 2))
    ks, kr = (w @ s) / w.sum(1), (w @ r) / w.sum(1)
    if os.environ.get("CONFIRM") == "race":
        return race(obj, space, x, s, ks, kr, mean, seed)
    k = int(os.environ.get("CONFIRM", "3"))
    order = sorted(range(len(x)), key=lambda i: (-s[i], -ks[i], -kr[i], i))[:k]
    per = 12 // k if k == 3 else 13 // (k + 1)
    pool = [(x[i], per) for i in order] + [(np.array(mean), 13 - per * k)]
    best, key = None, None
    trial_seed = seed
    for rank, (u, n) in enumerate(pool):
        res = evaluate(obj, [to_action(u, space)] * n, trial_seed)
        trial_seed += n
        k = ((sum(q["success"] for q in res) + 1) / (n + 2), n, np.mean([q["reward"] for q in res]), -rank)
        if key is None or k > key:
            best, key = u, k
    return best


def race(obj, space, x, s, ks, kr, mean, seed, rounds=((4, 2), (2, 2), (1, 1))):
    """Confirmation as a race over 13 trials: the mean and the top 3 get 2 trials each, the 2
    leading then 2 more each, the leader 1 more; leaders by Laplace's rate over all their
    trials, then trials, then mean reward."""
    order = sorted(range(len(x)), key=lambda i: (-s[i], -ks[i], -kr[i], i))[:3]
    pool = [np.array(mean)] + [x[i] for i in order]
    tally = [[0, 0, 0.0] for _ in pool]  # successes, trials, reward sum
    alive = list(range(len(pool)))
    trial_seed = seed
    key = lambda j: ((tally[j][0] + 1) / (tally[j][1] + 2), tally[j][1],  # noqa: E731
                     tally[j][2] / max(tally[j][1], 1), -j)
    for keep, n in rounds:
        alive = sorted(alive, key=key, reverse=True)[:keep] if tally[0][1] else alive[:keep]
        for j in alive:
            res = evaluate(obj, [to_action(pool[j], space)] * n, trial_seed)
            trial_seed += n
            tally[j][0] += sum(q["success"] for q in res)
            tally[j][1] += n
            tally[j][2] += sum(q["reward"] for q in res)
    return pool[max(range(len(pool)), key=key)]


def prctile(data, p):
    """pycma's Mh.prctile: the p-th percentile with linear interpolation between the sorted
    values' midpoints."""
    x = np.sort(np.asarray(data, float))
    n = len(x)
    i = p / 100.0 * n - 0.5
    if i <= 0:
        return x[0]
    if i >= n - 1:
        return x[-1]
    lo = int(np.floor(i))
    return x[lo] + (i - lo) * (x[lo + 1] - x[lo])


def uh_measure(fit, fitre, idx, theta=0.5):
    """pycma's NoiseHandler.update_measure: the mean, over the re-tried candidates, of their
    rank change between the two evaluations minus the change chance alone gives."""
    lam = len(fit)
    order = np.argsort(np.array(fit + fitre), kind="stable")
    ranks = np.argsort(order, kind="stable").reshape((2, lam))
    delta = ranks[0] - ranks[1] - np.sign(ranks[0] - ranks[1])
    r = np.arange(1, 2 * lam)
    limits = [0.5 * (prctile(np.abs(r - (ranks[0, i] + 1 - (ranks[0, i] > ranks[1, i]))), theta * 50)
                     + prctile(np.abs(r - (ranks[1, i] + 1 - (ranks[1, i] > ranks[0, i]))), theta * 50))
              for i in idx]
    return float(np.mean(np.abs(delta[idx]) - np.maximum(limits, 1)))


def run(obj, space, run_seed, gens):
    dim = 8 if space == "full" else 7
    x0 = ((INITIAL - LO) / (HI - LO))[:dim]
    sigma0 = float(os.environ.get("SIGMA0", "0.05"))
    pop = int(os.environ.get("POP", "13"))
    reps = int(os.environ.get("REPS", "1"))
    options = {"popsize": pop, "bounds": [0, 1], "seed": run_seed, "verbose": -9}
    options.update(json.loads(os.environ.get("OPTS", "{}")))
    if os.environ.get("STDS"):
        options["CMA_stds"] = [float(v) for v in os.environ["STDS"].split(",")][:dim]
    es = cma.CMAEvolutionStrategy(list(x0), sigma0, options)
    pad = lambda u: np.concatenate([u, [0.5] * (8 - dim)])  # noqa: E731
    xs, rewards, successes, drops = [], [], [], []
    first_success, mean_before_last = None, None
    done = 0
    shrunk = False
    uh, noise_s = os.environ.get("UH") == "1", 0.0
    paper = os.environ.get("PROTOCOL") == "paper"
    for gen in range(gens):
        if gen == gens - 1:
            mean_before_last = pad(es.mean)
            history = (list(xs), list(rewards), list(successes))
        batch = es.ask()
        res = evaluate(obj, [to_action(pad(u), space) for u in batch for _ in range(reps)],
                       100000 * run_seed + 13 * gen)
        if uh:
            # UH-CMA-ES (Hansen et al. 2009, pycma's NoiseHandler): re-try the first and the best
            # of the rest once; a rank change beyond what chance gives means the noise hides
            # the ranking, so the step grows.
            f0 = [-q["reward"] for q in res]
            idx = [0, 1 + int(np.argmin(f0[1:]))]
            again = evaluate(obj, [to_action(pad(batch[i]), space) for i in idx],
                             100000 * run_seed + 13 * gen + len(batch))
            fre = list(f0)
            for i, q in zip(idx, again):
                fre[i] = -q["reward"]
            noise_s = noise_s + 0.3 * (uh_measure(f0, fre, idx) - noise_s)
            for i, q in zip(idx, again):
                res[i] = dict(res[i], reward=(res[i]["reward"] + q["reward"]) / 2,
                              extra=q)
        f = []
        for k, u in enumerate(batch):
            rs = res[k * reps:(k + 1) * reps]
            for q in rs + [q["extra"] for q in rs if "extra" in q]:
                done += 1
                if q["success"] and first_success is None:
                    first_success = done
                xs.append(pad(u))
                drops.append(q["dropped"])
                rewards.append(q["reward"])
                successes.append(q["success"])
            f.append(-np.mean([q["reward"] + BONUS * q["success"] for q in rs]))
        es.tell(batch, f)
        if paper and first_success is not None:
            # The paper's protocol for the brush and the screwdriver: stop after the first
            # generation with a success and hand over the first success.
            u = xs[first_success - 1]
            a = to_action(u, space)
            return wins(obj, a), wins(obj, to_action(pad(es.mean), space)), wins(obj, a), first_success
        if SHRINK != 1 and first_success is not None and not shrunk:
            # The first success: narrow the search once.
            es.sigma *= SHRINK
            shrunk = True
            if RECENTRE:
                # Move the mean to the generation's best success.
                wins_now = [k for k in range(len(xs) - len(batch) * reps, len(xs)) if successes[k]]
                if wins_now:
                    es.mean = np.array(xs[max(wins_now, key=lambda k: rewards[k])][:dim])
        if RESTART_AT and gen + 1 == RESTART_AT and first_success is None:
            # No success yet: a fresh search from the best-rewarded trial.
            pool = [k for k in range(len(xs)) if not drops[k]] or list(range(len(xs)))
            if os.environ.get("RESTART_FROM") != "held":
                pool = list(range(len(xs)))
            start = list(xs[max(pool, key=lambda k: (rewards[k], -k))][:dim])
            es = cma.CMAEvolutionStrategy(start, sigma0, dict(options, seed=run_seed + 1000))
        if GROW != 1 and first_success is None:
            # No trial has succeeded yet: widen the search.
            es.sigma *= GROW
        if uh and noise_s > 0:
            es.sigma *= 1 + 2.0 / (dim + 10)
    best = xs[int(np.argmax(rewards))]
    chosen = chosen_by_confirmation(obj, space, *history, mean_before_last,
                                    100000 * run_seed + 13 * (gens - 1))
    return (wins(obj, to_action(best, space)), wins(obj, to_action(pad(es.mean), space)),
            wins(obj, to_action(chosen, space)), first_success)


if __name__ == "__main__":
    obj = sys.argv[1]
    space = sys.argv[2] if len(sys.argv) > 2 else "full"
    runs = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    gens = int(sys.argv[4]) if len(sys.argv) > 4 else 10
    passed, half, firsts = 0, 0, []
    first = int(os.environ.get("SEED0", "1"))
    for s in range(first, first + runs):
        wb, wm, wc, fs = run(obj, space, s, gens)
        passed += wc >= 9
        half += wc >= 5
        firsts.append(fs if fs is not None else float("inf"))
        print(f"{obj} {space} run {s}: best-reward action {wb}/10, final mean {wm}/10, "
              f"confirmed choice {wc}/10, first success at trial {fs}")
    print(f"{obj} {space}: confirmed choice reaches 5/10 in {half} of {runs} runs; "
          f"trials to the first success: median {np.median(firsts)}")
    print(f"{obj} {space}: confirmed choice passes 9/10 in {passed} of {runs} runs")

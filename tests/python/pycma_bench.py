"""pycma's side of `softspin-bench cmaes`: median evaluations to f <= 1e-8 on the 8-D sphere,
Rosenbrock and ellipsoid (condition 1e6), default settings. Prints JSON."""

import json
import sys

import numpy as np
import cma

SEEDS = int(sys.argv[1]) if len(sys.argv) > 1 else 25
N = 8


def sphere(x):
    return float(np.sum(np.asarray(x) ** 2))


def rosenbrock(x):
    x = np.asarray(x)
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


def ellipsoid(x):
    x = np.asarray(x)
    return float(np.sum(1e6 ** (np.arange(N) / (N - 1)) * x ** 2))


def evals_to_target(f, x0, sigma0, seed):
    es = cma.CMAEvolutionStrategy([x0] * N, sigma0, {"seed": seed, "verbose": -9,
                                                      "ftarget": 1e-8, "maxfevals": 1e6})
    while not es.stop():
        xs = es.ask()
        fs = [f(x) for x in xs]
        for k, v in enumerate(fs):
            if v <= 1e-8:
                return es.countevals + k + 1
        es.tell(xs, fs)
    return None


out = {}
for name, f, x0, s0 in [("sphere", sphere, 1.0, 0.5), ("rosenbrock", rosenbrock, 0.0, 0.5),
                        ("ellipsoid", ellipsoid, 1.0, 0.5)]:
    runs = [evals_to_target(f, x0, s0, seed) for seed in range(1, SEEDS + 1)]
    ok = [r for r in runs if r is not None]
    out[name] = {"median_evals": float(np.median(ok)) if ok else None,
                 "failed": len(runs) - len(ok), "cma_version": cma.__version__}
print(json.dumps(out))

"""Timings of the reachable-set core (nerfreach.reach); prints each figure beside its target.

Targets: the error sets of 20 steps in 26 directions (build, support and tube) in <= 1 ms at
the median; the time-varying support function of a fast rotation is rounded outward (never
below the exact value: a correctness target). Writes ``outputs/bench/reach.json``.

Run: .venv/bin/python benchmarks/bench_reach.py [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
from _report import Target, write_results

from nerfreach.geometry import fibonacci_directions
from nerfreach.reach import (
    Box,
    LinearSystem,
    TimeVaryingSystem,
    error_sets,
    lemma1_contact,
    support_function,
    translated_templates,
)


def corner_directions() -> np.ndarray:
    """The 26 face, edge and corner directions of the cube (unit)."""
    D = np.array([d for d in itertools.product([-1, 0, 1], repeat=3) if any(d)], dtype=float)
    return D / np.linalg.norm(D, axis=1)[:, None]


def timed(function, repeats: int) -> tuple[float, float]:
    """Median and best wall time of ``function()`` in milliseconds."""
    function()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append((time.perf_counter() - start) * 1e3)
    return float(np.median(samples)), float(np.min(samples))


FIGURES: dict[str, dict[str, float]] = {}
"""Each reported figure's median and best time (ms), by label."""


def report(label: str, timing: tuple[float, float], target: str = "reported") -> None:
    median, best = timing
    FIGURES[label.strip()] = {"median_ms": median, "best_ms": best}
    print(f"{label:<58s} median {median:9.3f} ms   best {best:9.3f} ms   target {target}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200, help="timed runs per figure")
    parser.add_argument("--quick", action="store_true", help="5 repeats (a check that it runs)")
    args = parser.parse_args(argv)
    repeats = 5 if args.quick else max(args.repeats, 5)

    system = LinearSystem.double_integrator(3)
    estimation_error = Box.symmetric([0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
    actuation_error = Box.symmetric([0.3, 0.3, 0.3])
    directions_26 = corner_directions()
    directions_200 = fibonacci_directions(200)

    def error_sets_pipeline(steps: int, directions: np.ndarray, model=system, E0=None, W=None):
        def run() -> None:
            sets = error_sets(model, E0 or estimation_error, W or actuation_error, 0.1, steps)
            sets.position_support(directions)
            sets.position_tube_support(directions)

        return run

    print("nerfreach.reach benchmarks (6-state double integrator unless noted)")
    report(
        "error sets N=20 x 26 dirs (build + support + tube)",
        timed(error_sets_pipeline(20, directions_26), repeats),
        "<= 1 ms in all",
    )
    sets = error_sets(system, estimation_error, actuation_error, 0.1, 20)
    report(
        "  position_support only, N=20 x 26",
        timed(lambda: sets.position_support(directions_26), repeats),
    )
    report(
        "error sets N=100 x 200 dirs (build + support + tube)",
        timed(error_sets_pipeline(100, directions_200), repeats),
    )
    asymmetric = Box([-0.4, -0.2, -0.3], [0.2, 0.3, 0.1])
    report(
        "error sets N=20 x 26, asymmetric W",
        timed(error_sets_pipeline(20, directions_26, W=asymmetric), repeats),
    )
    full_state = np.random.default_rng(0).normal(size=(26, 6))
    report(
        "  full-state support N=20 x 26 (closed form, sign changes)",
        timed(lambda: sets.support(full_state), repeats),
    )
    damped = LinearSystem(
        np.block([[np.zeros((3, 3)), np.eye(3)], [-0.5 * np.eye(3), -0.4 * np.eye(3)]]),
        np.vstack([np.zeros((3, 3)), np.eye(3)]),
    )
    report(
        "error sets N=20 x 26, general LTI (quadrature)",
        timed(error_sets_pipeline(20, directions_26, model=damped), max(repeats // 20, 5)),
    )

    initial = Box([-0.1, -0.1, -0.1, 0.4, -0.2, 0.0], [0.1, 0.1, 0.1, 0.6, 0.0, 0.2])
    inputs = Box.symmetric([1.0, 1.0, 1.0])
    lifted_26 = np.hstack([directions_26, np.zeros_like(directions_26)])
    report(
        "support_function 26 dirs, t=1 s (closed form)",
        timed(lambda: support_function(system, initial, inputs, 1.0, lifted_26), repeats),
    )
    report(
        "support_function 26 dirs, t=1 s, general LTI (quadrature)",
        timed(
            lambda: support_function(damped, initial, inputs, 1.0, lifted_26), max(repeats // 20, 5)
        ),
    )
    report(
        "lemma1_contact 26 dirs, t=1 s, 50 steps (double integrator)",
        timed(
            lambda: lemma1_contact(system, initial, inputs, 1.0, lifted_26), max(repeats // 10, 5)
        ),
    )
    report(
        "lemma1_contact 26 dirs, t=1 s, 50 steps (general LTI)",
        timed(
            lambda: lemma1_contact(damped, initial, inputs, 1.0, lifted_26), max(repeats // 20, 5)
        ),
    )
    varying = TimeVaryingSystem.from_lti(system)
    report(
        "lemma1_contact 26 dirs, t=1 s, 50 steps (LTV code path)",
        timed(lambda: lemma1_contact(varying, initial, inputs, 1.0, lifted_26), 5),
    )
    report(
        "support_function 26 dirs, t=1 s (LTV code path, ODE, rounded out)",
        timed(lambda: support_function(varying, initial, inputs, 1.0, lifted_26), 5),
    )
    # A fast rotation: its support function has a kink at every half period. The quick run
    # turns 10 times slower (31 kinks instead of 318).
    omega = 50.0 if args.quick else 500.0
    kinks = int(2.0 * omega // np.pi)
    slow = 1 if args.quick else 3
    rotation = TimeVaryingSystem.from_lti(
        LinearSystem(np.array([[0.0, omega], [-omega, 0.0]]), np.array([[0.0], [1.0]]))
    )
    unit = Box.symmetric([1.0])
    direction = np.array([1.0, 0.0])
    value = support_function(rotation, np.zeros(2), unit, 2.0, direction)
    # int_0^2 |sin(w r)| dr = (2 N + 1 - cos(2 w - N pi)) / w, N half periods.
    exact = (2 * kinks + 1.0 - np.cos(2.0 * omega - kinks * np.pi)) / omega
    report(
        f"support_function, {omega:g} rad/s rotation, t=2 s (LTV, {kinks} kinks)",
        timed(lambda: support_function(rotation, np.zeros(2), unit, 2.0, direction), slow),
        f"value - exact = {value - exact:.2e} (>= 0)",
    )
    contact = lemma1_contact(rotation, np.zeros(2), unit, 2.0, direction)
    switches = int(contact.switching_times[0].size)
    report(
        f"lemma1_contact, {omega:g} rad/s rotation, t=2 s (LTV)",
        timed(lambda: lemma1_contact(rotation, np.zeros(2), unit, 2.0, direction), slow),
        f"{switches} of {kinks} switches",
    )
    templates = translated_templates(
        system, estimation_error, inputs, [0.1 * k for k in range(1, 6)], directions_26
    )
    state = np.array([1.0, 2.0, 0.5, 0.3, -0.2, 0.1])
    report(
        "estimator tick: 5 translated templates (superposition)",
        timed(lambda: templates.all(state), repeats),
    )
    targets = [
        Target(
            "error sets N=20 x 26 dirs, median",
            FIGURES["error sets N=20 x 26 dirs (build + support + tube)"]["median_ms"],
            "<=",
            1.0,
            "ms",
        ),
        Target(
            "LTV support of a fast rotation minus the exact value",
            float(value - exact),
            ">=",
            0.0,
            correctness=True,
        ),
        Target("Lemma-1 switches of a fast rotation", switches, "==", kinks, correctness=True),
    ]
    return write_results("reach", FIGURES, targets, quick=args.quick)


if __name__ == "__main__":
    raise SystemExit(main())

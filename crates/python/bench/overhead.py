"""What a Python estimator costs per control step, beside the native lsm's.

Each variant runs `simulate` on one object for `--duration` s (one step per 10 ms period, the
approach's included) `--repeats` times; the figure is the median wall time per step. The
variants:

- fixed:1+pi: a native constant estimate (Rust): the loop without an estimator's work, the
  baseline every estimator's cost is measured from;
- lsm+pi: the native least-squares estimator (Rust);
- const+pi: a Python estimator that returns 1.0: the price of crossing into Python and back
  (taking the GIL, building the Sample, the method call, the float);
- ema+pi: the Python EMA of the tests (its own arithmetic on top);
- and the EMA's update called from a plain Python loop on the same samples, which is the
  part of ema+pi's cost that is the estimator's own work.

Usage: python crates/python/bench/overhead.py [--object NAME] [--duration S] [--repeats N] [--json]
"""

import argparse
import json
import pathlib
import statistics
import sys
import time

import adaptigrip

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from conftest import Ema  # noqa: E402


class Const:
    def reset(self):
        pass

    def update(self, sample):
        return 1.0


def time_variants(variants, object_name, duration_s, repeats):
    """Median wall time per step of each variant; the variants take turns within every
    repeat (after one warm-up round), so that a slower or faster spell of the machine falls
    on all of them alike."""
    times = {name: [] for name, _ in variants}
    steps, result = {}, None
    for round_ in range(repeats + 1):
        for name, combination in variants:
            start = time.perf_counter()
            result = adaptigrip.simulate(object_name, combination, duration_s=duration_s)
            elapsed = time.perf_counter() - start
            steps[name] = len(result["trace"]["force_n"])
            if round_ > 0:
                times[name].append(elapsed)
    rows = {name: {"us_per_step": statistics.median(t) / steps[name] * 1e6, "steps": steps[name]}
            for name, t in times.items()}
    return rows, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="linear_1")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    variants = [
        ("fixed:1+pi", "fixed:1+pi"),
        ("lsm+pi", "lsm+pi"),
        ("const+pi", adaptigrip.Combination(Const, "pi", name="const+pi")),
        ("ema+pi", adaptigrip.Combination(Ema, "pi", name="ema+pi")),
    ]
    rows, last = time_variants(variants, args.object, args.duration, args.repeats)
    # The EMA's own work: its update on the samples of a run, from a plain Python loop.
    trace = last["trace"]
    samples = [
        adaptigrip.Sample(t, f, x)
        for t, f, x in zip(trace["sample_time_s"], trace["force_n"], trace["position_mm"])
    ]
    own = []
    for _ in range(args.repeats):
        ema = Ema()
        start = time.perf_counter()
        for s in samples:
            ema.update(s)
        own.append(time.perf_counter() - start)
    rows["ema.update alone (Python loop)"] = {
        "us_per_step": statistics.median(own) / len(samples) * 1e6,
        "steps": len(samples),
    }
    base = rows["fixed:1+pi"]["us_per_step"]
    for name, row in rows.items():
        if "alone" not in name:
            row["estimator_us_per_step"] = row["us_per_step"] - base
    if args.json:
        print(json.dumps({"object": args.object, "duration_s": args.duration, "repeats": args.repeats,
                          "median_us_per_step": rows}, indent=2))
        return
    print(f"{args.object}, {args.duration} s, median of {args.repeats} runs (whole loop per step: plant, estimator, controller)")
    print("(each figure includes the run's fixed costs, spread over its steps: building the parts, the metrics, the arrays)")
    print(f"{'variant':34} {'us/step':>9} {'estimator us/step':>18}")
    for name, row in rows.items():
        extra = row.get("estimator_us_per_step")
        extra = f"{extra:18.2f}" if extra is not None else f"{row['us_per_step']:18.2f}"
        print(f"{name:34} {row['us_per_step']:9.2f} {extra}")
    lsm = rows["lsm+pi"]["estimator_us_per_step"]
    crossing = rows["const+pi"]["estimator_us_per_step"]
    ema = rows["ema+pi"]["estimator_us_per_step"]
    ratio = f", {ema / lsm:.1f}x the native lsm's {lsm:.2f} us" if lsm > 0.005 else \
        f"; the native lsm's ({lsm:.2f} us) is within the timing noise"
    print(f"crossing into Python and back: {crossing:.2f} us per step; the Python EMA costs {ema:.2f} us per step{ratio}")


if __name__ == "__main__":
    main()

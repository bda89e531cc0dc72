r"""verify's figures at 10 Hz against the exact response and against what the samples allow.

What is measured
----------------
For each held-out case of ``tests/test_verify_heldout.py`` (period T, jitter, damping ζ of the
0.6 Hz mode; 0.05 s ramps, 1 % meter noise, 600 s, a 10 Hz meter) and each of ``--records``
records (seeds 11, 12, ...: the held-out tests' seed first), the held-out tests' own generator
writes the trace and ``advisor.verify`` judges it. Its upper figure (what the verdict rests on)
and central figure are divided by

* the exact modal response of the noise-free power (the tests' reference, lsim on 5 ms), and
* the largest and smallest exact responses of the powers with *the same samples*
  (``tests/test_verify_information_limit.py``: each edge with no sample on its ramp moved
  within its unobserved interval, to push the peak up, or down by a linear programme).

``max/min`` above 1.10 says the issue's goal (a figure between 1.00 and 1.10 of the exact
response) cannot be met on that record by any figure that is never optimistic;
``upper/max_consistent`` at least 1 says verify's figure is not optimistic for any of those
powers, and how far above the largest it stands says how much it gives away by knowing the ramp
and the noise only from the record. Written to ``--out`` (default
``benchmarks/results/verify-10hz.json``): every record's numbers and each case's range. Run from
the repository's root: ``python benchmarks/bench_verify_10hz.py`` (about 15 s a record).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' generator

from machine import machine_facts

from tests.test_verify_heldout import _exact_mhz, _judge, _record
from tests.test_verify_information_limit import consistent_extremes

RESULTS = Path(__file__).resolve().parent / "results" / "verify-10hz.json"
#: (period [s], jitter [-], damping ratio [-]): the held-out cases (tests/test_verify_heldout.py)
CASES = [
    (1 / 0.6, 0.00, 0.03),
    (1 / 0.6, 0.02, 0.03),
    (1 / 0.6, 0.03, 0.10),
    (1.75, 0.02, 0.03),
    (1.75, 0.03, 0.10),
    (2.5, 0.02, 0.03),
    (3.31, 0.01, 0.05),
    (5.0, 0.03, 0.03),
]
RATE_HZ = 10.0


def measure(period_s: float, jitter: float, zeta: float, seed: int) -> dict[str, float]:
    """One record's figures and responses [mHz] and their ratios [-]."""
    times, levels, _, warm, t, p, _ = _record(period_s, jitter, RATE_HZ, zeta, seed)
    high_t, low_t, free = consistent_extremes(times, levels, t, zeta, warm)
    exact, high, low = (_exact_mhz(x, levels, zeta, -warm) for x in (times, high_t, low_t))
    row = _judge(t, p, period_s, zeta).modes.iloc[0]
    upper, central = float(row.deviation_upper_mhz), float(row.deviation_mhz)
    return {
        "seed": seed,
        "free_edges": free,
        "exact_mhz": exact,
        "max_consistent_mhz": high,
        "min_consistent_mhz": low,
        "upper_mhz": upper,
        "central_mhz": central,
        "upper_over_exact": upper / exact,
        "central_over_exact": central / exact,
        "upper_over_max_consistent": upper / high,
        "max_over_exact": high / exact,
        "max_over_min": high / low,
    }


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--records", type=int, default=7, help="records per case (default 7)")
    p.add_argument("--out", type=Path, default=RESULTS, help="JSON file to write")
    args = p.parse_args(argv)
    if args.records < 1:
        p.error("--records must be at least 1")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Measure every case, write the JSON, print the table."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    cases = []
    for period_s, jitter, zeta in CASES:
        records = [measure(period_s, jitter, zeta, 11 + k) for k in range(args.records)]
        span = {
            key: [min(r[key] for r in records), max(r[key] for r in records)]
            for key in records[0]
            if key.endswith(("_over_exact", "_over_max_consistent", "_over_min"))
        }
        case = {"period_s": period_s, "jitter": jitter, "damping_ratio": zeta}
        cases.append({**case, "range": span, "records": records})
        print(
            f"T={period_s:.3f} s jitter={jitter:.0%} zeta={zeta}: "
            + ", ".join(f"{k} {lo:.3f}-{hi:.3f}" for k, (lo, hi) in span.items()),
            file=sys.stderr,
            flush=True,
        )
    result = {
        "benchmark": "bench_verify_10hz",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "machine": machine_facts(),
        "settings": {
            "meter_hz": RATE_HZ,
            "records_per_case": args.records,
            "seeds": list(range(11, 11 + args.records)),
            "generator": "tests/test_verify_heldout.py::_record (0.05 s ramps, 1 % noise, 600 s)",
            "reference": "tests/test_verify_heldout.py::_exact_mhz (lsim, 5 ms)",
            "consistent_powers": "tests/test_verify_information_limit.py::consistent_extremes",
            "load_average_before": list(os.getloadavg()),
        },
        "cases": cases,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"results written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

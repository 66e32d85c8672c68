"""Tally the outcomes of many scenario mutants, per mutation class (issue #16).

Usage::

    python tests/fuzz_tally.py [N] [SEED]

runs ``N`` mutants (default 3000) of the mutations of ``tests/test_fuzz_scenarios.py``,
cycling through the file kinds (train, route, TTOBench) and the mutation classes, with
the random choices of ``random.Random(SEED)`` (default 0), and prints per class how many
loaded into a valid model, how many were refused with a ``RailOcpError``, how many
raised anything else (by exception type) and how many took longer than the limit
(10 s, then cut off). Point ``PYTHONPATH`` at another checkout to tally its code.
"""

from __future__ import annotations

import collections
import itertools
import logging
import random
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_fuzz_scenarios import BASES, MUTATIONS, outcome

LIMIT_S = 10


class _Hang(BaseException):
    """Raised by the alarm: not an Exception, so no handler in the code under test eats it."""


def _alarm(signum: int, frame: object) -> None:
    raise _Hang


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    logging.disable(logging.WARNING)
    rnd = random.Random(seed)
    signal.signal(signal.SIGALRM, _alarm)
    tally: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    slowest: dict[str, float] = collections.defaultdict(float)
    cases = itertools.cycle(itertools.product(BASES, MUTATIONS))
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(n):
            kind, mutation = next(cases)
            name = rnd.choice(BASES[kind])
            key = f"{kind}/{mutation}"
            t0 = time.perf_counter()
            signal.alarm(LIMIT_S)
            try:
                result = outcome(kind, name, mutation, rnd, Path(tmp))
            except _Hang:
                result = "hang"
            except Exception as exc:
                result = f"crash:{type(exc).__name__}"
            finally:
                signal.alarm(0)
            tally[key][result] += 1
            slowest[key] = max(slowest[key], time.perf_counter() - t0)
    print(
        f"{'class':28s} {'mutants':>7s} {'loaded':>7s} {'refused':>7s} {'other':>7s} {'max s':>6s}  other outcomes"
    )
    total: collections.Counter[str] = collections.Counter()
    for key in sorted(tally):
        c = tally[key]
        total.update(c)
        other = {k: v for k, v in c.items() if k not in ("loaded", "refused")}
        print(
            f"{key:28s} {sum(c.values()):7d} {c['loaded']:7d} {c['refused']:7d} {sum(other.values()):7d} "
            f"{slowest[key]:6.2f}  {', '.join(f'{k} {v}' for k, v in sorted(other.items()))}"
        )
    other = {k: v for k, v in total.items() if k not in ("loaded", "refused")}
    print(
        f"{'all':28s} {sum(total.values()):7d} {total['loaded']:7d} {total['refused']:7d} "
        f"{sum(other.values()):7d}         {', '.join(f'{k} {v}' for k, v in sorted(other.items()))}"
    )


if __name__ == "__main__":
    main()

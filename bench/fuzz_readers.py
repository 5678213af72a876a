"""Fuzz every log reader with damaged real logs. Plain command, not a test:

    python bench/fuzz_readers.py                  # about 15 minutes
    python bench/fuzz_readers.py --flips 10 --random 50

tests/test_readers.py runs a bounded sample of the same in the suite. Here every
reader (the summary, --json, --plot, --html, --verify, --what-if, identify,
export)
reads each golden log (real pty runs) cut after every one of its records, then
the logs with bits flipped inside one chunk (its header, body or CRC), then
random bytes with and without the MCAP magic. The plot and the page, a second
or two each, read every tenth case. A reader may answer with a real
result (exit 0; 1 for a --verify that diverges) or with one line on stderr and
exit 2; a traceback, a second line or a ``None`` in the output is a failure,
and its input is kept in bench/results/fuzz_readers/ to reproduce.

Writes bench/results/fuzz_readers.json.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import platform
import random
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
GOLDEN = sorted((ROOT / "tests" / "golden").glob("*.mcap"))
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from readerkit import MAGIC, readers, records, verdict  # noqa: E402

PLOT_STRIDE = 10


def read(args: list[str], log: Path) -> tuple[int, str, str]:
    from rigd.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([*args, str(log)])
        except SystemExit as exc:  # argparse
            rc = int(exc.code or 0)
        except Exception:
            err.write(traceback.format_exc())
            rc = -1
    return rc, out.getvalue(), err.getvalue()


class Campaign:
    def __init__(self, tmp: Path, keep: Path) -> None:
        self.tmp, self.keep = tmp, keep
        self.answers: Counter[str] = Counter()
        self.failures: list[dict[str, object]] = []
        self.n = 0

    def run(self, case: str, data: bytes) -> None:
        log = self.tmp / "case.mcap"
        log.write_bytes(data)
        self.n += 1
        for name, args in readers(self.tmp).items():
            if name in ("plot", "html") and self.n % PLOT_STRIDE:
                continue  # a figure or a page takes a second or two: every tenth case
            rc, out, err = read(args, log)
            wrong = verdict(rc, out, err, name)
            self.answers[f"{name} exit {rc}"] += 1
            if wrong:
                kept = self.keep / f"{len(self.failures):03d}.mcap"
                kept.write_bytes(data)
                self.failures.append(
                    {
                        "case": case,
                        "reader": name,
                        "wrong": wrong,
                        "input": kept.name,
                        "stderr": err[-800:],
                    }
                )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flips", type=int, default=40, help="damaged-chunk cases per log")
    p.add_argument("--random", type=int, default=200, help="random-bytes cases")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    keep = HERE / "results" / "fuzz_readers"
    keep.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    t0, cases = time.perf_counter(), Counter[str]()
    with tempfile.TemporaryDirectory() as tmp:
        camp = Campaign(Path(tmp), keep)
        for golden in GOLDEN:
            data = golden.read_bytes()
            recs = records(data)
            for _, _, end in recs:
                camp.run(f"{golden.name} cut at {end}", data[:end])
                cases["truncation"] += 1
            chunks = [(a, b) for op, a, b in recs if op == 6]
            for _ in range(args.flips):
                damaged, (a, b) = bytearray(data), rng.choice(chunks)
                for _ in range(rng.randint(1, 4)):
                    damaged[rng.randrange(a, b)] ^= 1 << rng.randrange(8)
                camp.run(f"{golden.name} flipped in chunk at {a}", bytes(damaged))
                cases["flipped"] += 1
            print(f"{golden.name}: {len(camp.failures)} failures so far", file=sys.stderr)
        for _ in range(args.random):
            noise = rng.randbytes(rng.randrange(0, 65536))
            camp.run("random", (MAGIC if rng.random() < 0.5 else b"") + noise)
            cases["random"] += 1
    result = {
        "command": "python bench/fuzz_readers.py " + " ".join(sys.argv[1:]),
        "host": platform.node(),
        "python": platform.python_version(),
        "logs": [g.name for g in GOLDEN],
        "cases": dict(cases),
        "reads": sum(camp.answers.values()),
        "answers": dict(sorted(camp.answers.items())),
        "failures": camp.failures,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (HERE / "results" / "fuzz_readers.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("cases", "reads", "seconds")}))
    print(f"{len(camp.failures)} failures", file=sys.stderr)
    return 1 if camp.failures else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Coverage-guided fuzzing of the frame decoder with atheris (libFuzzer). Plain
command, not a test:

    pip install -e '.[fuzz]'
    python bench/fuzz_decoder.py                 # 5 minutes
    python bench/fuzz_decoder.py --seconds 60

The same properties as the hypothesis tests in tests/test_protocol.py, on
inputs libFuzzer grows from a corpus of valid streams (mutated valid streams
and arbitrary bytes alike):

- feeding any bytes never raises;
- the frames are the same whatever the chunking (cut points from the input);
- every decoded frame re-encodes to a span of the input whose CRC is good (no
  frame with a wrong CRC comes out);
- every byte is accounted for: in a frame, skipped, or still pending.

Writes bench/results/fuzz_decoder.json (runs, time, coverage, any failure).
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def harness() -> None:
    import atheris

    with atheris.instrument_imports():
        from rigd.core.protocol import (
            Decoder,
            Orientation,
            Status,
            crc16,
            encode_orientation,
            encode_status,
            frame_size,
        )

    def span(frame: Orientation | Status) -> bytes:
        if isinstance(frame, Orientation):
            return encode_orientation(frame.seq, frame.t_us, frame.raw, frame.frame_type)
        return encode_status(frame.seq, frame.flags, frame.throttle_applied)

    def one_input(data: bytes) -> None:
        cuts = sorted(data[:4])  # the first bytes choose where the stream is cut
        whole = Decoder()
        frames = whole.feed(data)
        chunked, pos = Decoder(), 0
        again = []
        for cut in [*cuts, len(data)]:
            again += chunked.feed(data[pos : max(pos, cut)])
            pos = max(pos, cut)
        if again != frames:
            raise AssertionError("chunking changed the frames")
        used = 0
        for f in frames:
            raw = span(f)  # type: ignore[arg-type]
            if raw not in data or crc16(raw[2:-2]) != int.from_bytes(raw[-2:], "little"):
                raise AssertionError(f"frame not a CRC-valid span of the input: {f}")
            used += frame_size(raw[2])
        s = whole.stats
        if used + s.skipped_bytes + whole.pending != len(data):
            raise AssertionError("bytes not accounted for")

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


def seed_corpus(where: Path) -> None:
    from rigd.core.protocol import FrameType, encode_orientation, encode_status

    streams = [
        b"".join(encode_orientation(k, 1000 * k, [k] * 9, FrameType.ORIENT8) for k in range(5)),
        b"".join(
            encode_orientation(k, 5000 * k, [100 * k] * 9, FrameType.ORIENT16) for k in range(3)
        ),
        encode_status(1, 3, 500) + encode_orientation(2, 9, [1] * 9, FrameType.ORIENT8),
    ]
    for k, s in enumerate(streams):
        (where / f"seed{k}").write_bytes(s)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=int, default=300)
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args, rest = p.parse_known_args()
    if args.worker:
        sys.argv = [sys.argv[0], *rest]
        harness()
        return
    with tempfile.TemporaryDirectory() as tmp:
        corpus = Path(tmp) / "corpus"
        corpus.mkdir()
        seed_corpus(corpus)
        r = subprocess.run(
            [
                sys.executable,
                __file__,
                "--worker",
                f"-max_total_time={args.seconds}",
                "-max_len=512",
                f"-artifact_prefix={tmp}/",
                str(corpus),
            ],
            capture_output=True,
            text=True,
        )
        crashes = sorted(p.name for p in Path(tmp).glob("crash-*"))
        corpus_size = len(list(corpus.iterdir()))
    log = r.stderr
    done = re.findall(r"Done (\d+) runs in (\d+) second", log)
    cov = re.findall(r"cov: (\d+) ft: (\d+)", log)
    result = {
        "what": "atheris on rigd.core.protocol.Decoder: no exception, chunking-invariant, "
        "only CRC-valid spans of the input, every byte accounted for",
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
        "command": f"python bench/fuzz_decoder.py --seconds {args.seconds}",
        "runs": int(done[-1][0]) if done else None,
        "seconds": int(done[-1][1]) if done else None,
        "coverage_edges": int(cov[-1][0]) if cov else None,
        "features": int(cov[-1][1]) if cov else None,
        "corpus_entries": corpus_size,
        "failures": crashes,
        "exit_status": r.returncode,
        "passed": r.returncode == 0 and not crashes,
    }
    if not result["passed"]:
        result["log_tail"] = log[-3000:]
    out = HERE / "results" / "fuzz_decoder.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

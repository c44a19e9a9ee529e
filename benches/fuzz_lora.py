"""Fuzz the LoRa frame decoder: N inputs (default 100,000), no exception but FrameError.

The inputs (random bytes; frames with a valid CRC; authentic frames with random payloads;
frames signed with another key; valid frames cut, extended, with bytes changed) and the check
are those of the test suite's small run (tests/test_lora_frames.py), so both fuzz the same
thing.

    python benches/fuzz_lora.py [--examples N] [--seed S]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, seed, settings

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import test_lora_frames as t  # noqa: E402

from dynslam.devices.radio.frames import Deframer, FrameError, decode_frame  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random)")
    args = ap.parse_args()
    outcomes: Counter[str] = Counter()

    def classify(data: bytes) -> None:
        for chunk in Deframer().feed(data + b"\x00"):
            if isinstance(chunk, FrameError):
                outcomes["deframer:" + chunk.reason] += 1
                continue
            try:
                decode_frame(chunk, t.KEY)
                outcomes["accepted"] += 1
            except FrameError as exc:
                outcomes[exc.reason] += 1

    count = 0

    @settings(max_examples=args.examples, deadline=None, database=None,
              phases=[Phase.generate, Phase.shrink],
              suppress_health_check=list(HealthCheck))
    @given(t.frame_inputs())
    def run(data: bytes) -> None:
        nonlocal count
        count += 1
        t.check_decoder(data)  # raises on anything but FrameError (and checks re-encoding)
        classify(data)

    if args.seed is not None:
        run = seed(args.seed)(run)
    t0 = time.perf_counter()
    run()
    elapsed = time.perf_counter() - t0
    print(f"fuzz_lora: {count} inputs in {elapsed:.1f} s ({count / elapsed:.0f}/s), "
          f"no exception other than FrameError")
    total = sum(outcomes.values())
    print(f"frames decoded: {total}; outcome per frame:")
    for reason, n in outcomes.most_common():
        print(f"  {reason:>18}: {n:7d} ({n / total:.1%})")


if __name__ == "__main__":
    main()

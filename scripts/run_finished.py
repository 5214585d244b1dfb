"""Exit 0 when a training checkpoint has reached the end of its schedule, 1 while steps remain.

    .venv/bin/python scripts/run_finished.py runs/mt18/last.pt

A staged recipe (``make reproduce-multitask18``) runs stage after stage until this says the run is done.
"""

from __future__ import annotations

import sys

from polarnet_ms.checkpoint import CheckpointError, load_checkpoint


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: run_finished.py CHECKPOINT", file=sys.stderr)
        return 2
    try:
        ck = load_checkpoint(args[0], training=True)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    step, total = int(ck["step"]), int(ck["train_config"]["num_steps"])
    print(f"{args[0]}: step {step} of {total}")
    return 0 if step >= total else 1


if __name__ == "__main__":
    sys.exit(main())

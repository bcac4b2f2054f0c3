"""``python -m eval_corpus [--scenes-too] [--out DIR]``: regenerate the committed corpus files."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._generate import generate
from ._scenegen import write_scenes


def main() -> int:
    p = argparse.ArgumentParser(prog="python -m eval_corpus", description=__doc__)
    p.add_argument(
        "--out", type=Path, default=Path(__file__).parent, help="corpus folder (default: the package)"
    )
    p.add_argument("--scenes-too", action="store_true", help="also regenerate the synthetic scenes")
    args = p.parse_args()
    if args.scenes_too:
        write_scenes(args.out / "scenes")
    counts = generate(args.out)
    print(", ".join(f"{k}: {v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

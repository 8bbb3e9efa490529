"""Redraws ``table1.png`` from the ``table1.json`` of finished evaluations (``toolsynth eval``
writes both; this serves results written before the figure existed, or after editing its style).

    python scripts/table1_figure.py docs/results/eval docs/results/eval-hardened
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from learning.errors import LearningError
from learning.tables import draw_table1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Redraws table1.png from the table1.json of finished evaluations.")
    parser.add_argument("dirs", nargs="+", type=Path, help="folders holding a table1.json")
    args = parser.parse_args(argv)
    for d in args.dirs:
        path = d / "table1.json"
        if not path.is_file():
            print(f"{path}: no such file; give a folder that `toolsynth eval --out` wrote", file=sys.stderr)
            return 2
        try:
            print(draw_table1(json.loads(path.read_text()), d / "table1.png"))
        except (LearningError, json.JSONDecodeError) as exc:
            print(f"{path}: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Is the 2D check mirror-symmetric? Each pair judged again in the world mirrored left to right, as JSON.

    python benchmarks/mirror_check_probe.py --data data --splits val test-selection \
        --out docs/benchmarks/mirror_check.json

The world is symmetric in x: a task mirrored about x = 0 (target and boxes, ``TaskSpec.mirrored``)
with the tool mirrored too (a hook's side swapped, ``ToolSpec.mirrored``) is the same problem, with the same answer, which
``--selection-mirror`` and ``benchmarks/mirror_probe.py`` rely on. The 2D check
(``sim.feasibility``) tries a tool at a finite set of contact points (inset vertices in ring
order, then a grid from the polygon's lower-left corner), and that set is not the mirror image
of the mirrored tool's, so a pair whose answer hangs on a few millimetres can come out the other
way. This counts how often, per split and type.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

from side_lines_probe import probe_splits, split_pairs

from models.tools import footprint
from sim.dataset.reader import SplitReader
from sim.feasibility import check
from sim.specs import SCENARIO_TYPES


def probe(reader: SplitReader) -> dict[str, dict[str, int | float]]:
    counts: Counter = Counter()
    for task, tool, label in split_pairs(reader):
        counts[task.scenario, "pairs"] += 1
        if check(task.mirrored(), footprint(tool.mirrored())).feasible != label:
            counts[task.scenario, "flips"] += 1
            counts[task.scenario, "flips_of_feasible"] += int(label)
    out = {}
    for t in (*SCENARIO_TYPES, "all"):
        keys = SCENARIO_TYPES if t == "all" else (t,)
        n, k = sum(counts[s, "pairs"] for s in keys), sum(counts[s, "flips"] for s in keys)
        if n:
            out[t] = {"pairs": n, "flips": k, "feasible_turned_infeasible": sum(counts[s, "flips_of_feasible"]
                                                                              for s in keys),
                      "share": round(k / n, 4)}
    return out


if __name__ == "__main__":
    sys.exit(probe_splits(probe, __doc__.split("\n\n")[0], ["val", "test-selection"],
                          Path("docs/benchmarks/mirror_check.json")))

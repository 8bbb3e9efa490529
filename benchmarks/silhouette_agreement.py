"""Agreement of the 2D check on a tool's top-down silhouette with the check on its exact polygon.

    python benchmarks/silhouette_agreement.py --data data/val --pairs 2000 --json docs/results/silhouette_agreement.json

Imagined tools are judged from silhouettes, so the silhouette judge must agree with the exact
one. For each task-tool pair of a split (labels balanced per type) it judges the exact
footprint and the polygon traced from the stored 128 px top-down silhouette, and from fresh
renders of the same mesh at ``--sizes`` px; it reports the agreement overall and per type,
and lists the disagreements.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

from sim.dataset.store import write_json
from toolsynth.cliutil import command_line


def main() -> int:
    from sim import gl

    gl.configure()
    from models.tools import footprint, tool_mesh
    from sim.dataset.reader import SplitReader
    from sim.feasibility import check
    from sim.render import render_topdown_silhouette
    from sim.silhouette import mask_to_polygon
    from sim.specs import SCENARIO_TYPES

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--pairs", type=int, default=2000)
    p.add_argument("--sizes", type=int, nargs="+", default=[256, 512], help="fresh render sizes [px]")
    p.add_argument("--json", type=Path, default=Path("docs/results/silhouette_agreement.json"))
    args = p.parse_args()
    r = SplitReader(args.data)
    n = min(args.pairs, len(r))
    t0 = time.perf_counter()
    hi_res: dict[tuple[int, int], object] = {}
    agree = {s: defaultdict(int) for s in (128, *args.sizes)}
    total = defaultdict(int)
    disagreements = []
    for i in range(n):
        task = r.task(i)
        j = int(r.tool_ids[i][0])
        spec = r.tool_spec(j)
        exact = check(task, footprint(spec)).feasible
        _, sil = r.tool_views(j, [12])
        verdicts = {128: check(task, mask_to_polygon(sil[0])).feasible}
        for s in args.sizes:
            if (j, s) not in hi_res:
                hi_res[(j, s)] = mask_to_polygon(render_topdown_silhouette(tool_mesh(spec), s))
            verdicts[s] = check(task, hi_res[(j, s)]).feasible
        t = SCENARIO_TYPES[int(r.scenario[i])]
        total[t] += 1
        for s, v in verdicts.items():
            agree[s][t] += exact == v
        if any(v != exact for v in verdicts.values()):
            disagreements.append({"index": i, "type": t, "exact": exact, "tool": spec.to_dict(),
                                  **{f"silhouette_{s}": v for s, v in verdicts.items()}})
    report = {
        "command": command_line(), "split": r.split, "pairs": n,
        "fingerprint": r.manifest["fingerprint"],
        "agreement": {str(s): sum(a.values()) / n for s, a in agree.items()},
        "per_type": {str(s): {t: a[t] / total[t] for t in sorted(total)} for s, a in agree.items()},
        "labels_feasible": int(sum(int(r.labels[i][0]) for i in range(n))),
        "disagreements": disagreements, "wall_s": round(time.perf_counter() - t0, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.json, report)
    print(json.dumps({k: v for k, v in report.items() if k != "disagreements"}, indent=2))
    print(f"{len(disagreements)} disagreements")
    return 0


if __name__ == "__main__":
    sys.exit(main())

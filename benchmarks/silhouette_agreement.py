"""Agreement of the 2D check on a tool's top-down silhouette with the check on its exact polygon.

    python benchmarks/silhouette_agreement.py --data data/val --pairs 2000 --json docs/results/silhouette_agreement.json

Imagined tools are judged from silhouettes, so the silhouette judge must agree with the exact
one. For each task-tool pair of a split (labels balanced per type) it judges the exact
footprint and the polygon traced from the stored 128 px top-down silhouette, and from a
fresh 256 px render of the same mesh; it reports the agreement overall and per type, and
lists the disagreements.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path


def main() -> int:
    from sim import gl

    gl.configure()
    from models.tools import footprint, tool_mesh
    from sim.dataset.reader import SplitReader
    from sim.feasibility import check
    from sim.render import render_tool_views
    from sim.silhouette import mask_to_polygon
    from sim.specs import SCENARIO_TYPES

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="a split directory, e.g. data/val")
    p.add_argument("--pairs", type=int, default=2000)
    p.add_argument("--json", type=Path, default=Path("docs/results/silhouette_agreement.json"))
    args = p.parse_args()
    r = SplitReader(args.data)
    n = min(args.pairs, len(r))
    t0 = time.perf_counter()
    hi_res: dict[int, object] = {}
    agree = {128: defaultdict(int), 256: defaultdict(int)}
    total = defaultdict(int)
    disagreements = []
    for i in range(n):
        task = r.task(i)
        j = int(r.tool_ids[i][0])
        spec = r.tool_spec(j)
        exact = check(task, footprint(spec)).feasible
        _, sil = r.tool_views(j, [12])
        from_128 = check(task, mask_to_polygon(sil[0])).feasible
        if j not in hi_res:
            hi_res[j] = mask_to_polygon(render_tool_views(tool_mesh(spec), spec.texture, size=256)[1][12])
        from_256 = check(task, hi_res[j]).feasible
        t = SCENARIO_TYPES[int(r.scenario[i])]
        total[t] += 1
        agree[128][t] += exact == from_128
        agree[256][t] += exact == from_256
        if exact != from_128 or exact != from_256:
            disagreements.append({"index": i, "type": t, "exact": exact, "silhouette_128": from_128,
                                  "silhouette_256": from_256, "tool": spec.to_dict()})
    report = {
        "command": " ".join(["python", *sys.argv]), "split": r.split, "pairs": n,
        "fingerprint": r.manifest["fingerprint"],
        "agreement": {str(s): sum(a.values()) / n for s, a in agree.items()},
        "per_type": {str(s): {t: a[t] / total[t] for t in sorted(total)} for s, a in agree.items()},
        "labels_feasible": int(sum(int(r.labels[i][0]) for i in range(n))),
        "disagreements": disagreements, "wall_s": round(time.perf_counter() - t0, 1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "disagreements"}, indent=2))
    print(f"{len(disagreements)} disagreements")
    return 0


if __name__ == "__main__":
    sys.exit(main())

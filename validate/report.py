"""The file format the robot-check reports share: JSON with one compact line per row, and a
Markdown header of the run's settings (``validate.crosscheck``, ``validate.imagined``)."""

from __future__ import annotations

import json
from typing import Any

from sim.dataset.store import json_safe, write_text
from validate.verdict import SimVerdict


def write_rows_json(path: str, head: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    """Writes ``head`` and ``"rows"`` as indented strict JSON (``json_safe``), one compact line per
    row (a file of thousands of rows stays small and diffable); atomic, so a killed run leaves no
    half a report."""
    text = json.dumps(json_safe(head), indent=1, allow_nan=False)  # "{\n ...\n}" or "{}"
    body = ",\n".join(json.dumps(json_safe(r), separators=(",", ":"), allow_nan=False) for r in rows)
    write_text(path, (text[:-2] + ",\n" if head else "{\n") + ' "rows": [\n' + body + "\n ]\n}\n")


def sim_dict(verdict: SimVerdict) -> dict[str, Any]:
    """A sim verdict as a report row holds it: its stats to 5 significant digits."""
    d = verdict.to_dict()
    d["stats"] = {k: float(f"{v:.5g}") for k, v in d["stats"].items()}
    return d


def meta_header(meta: dict[str, Any]) -> str:
    """The run's settings as Markdown list items (nested ones left to the JSON)."""
    return "\n".join(f"- {k}: `{v}`" for k, v in meta.items() if not isinstance(v, dict))

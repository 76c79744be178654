"""docs/design.md documents every key a metrics.json can hold."""

import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from epn_lightning.data.datamodule import HighDDataModule
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.breakdown import AXES, GROUPS
from epn_lightning.report.metrics_json import QUANTITIES, build_metrics_json

DESIGN = Path(__file__).resolve().parents[1] / "docs" / "design.md"
HORIZONS = ("1s", "2s", "3s", "4s", "5s")


def full_payload(identity: dict[str, Any]) -> dict[str, Any]:
    """A metrics.json with every optional block: endpoint spread, breakdown, plan shift, and the
    data identities that epn-train / epn-eval add."""
    flat: dict[str, float] = {f"{q}_{h}": 1.0 for q in QUANTITIES for h in HORIZONS}
    flat.update({"miss_rate": 0.1, "samples": 10.0, "endpoint_spread": 0.5})
    for group in GROUPS:
        flat[f"breakdown/{group}/samples"] = 5.0
        flat.update(
            {f"breakdown/{group}/{a}/{q}_{h}": 1.0 for a in AXES for q in QUANTITIES for h in HORIZONS}
        )
    flat.update({f"plan_shift/{r}/longitudinal_5s": -0.5 for r in RELATION_NAMES})
    values = {f"test/{key}": value for key, value in flat.items()}
    payload = build_metrics_json(values, "best_of_k", 6, "ade", "epn", "highd", prefix="test/", plan="brake")
    return {**payload, "trained_on": identity, "evaluated_on": identity}


def key_names(value: Mapping[str, Any]) -> Iterator[str]:
    for key, inner in value.items():
        if key not in HORIZONS:
            yield key
        if isinstance(inner, Mapping):
            yield from key_names(inner)


def test_design_doc_names_every_metrics_json_key(tmp_path: Path) -> None:
    text = DESIGN.read_text(encoding="utf-8")
    section = text[text.index("## `metrics.json`") :]
    identity = HighDDataModule(cache_dir=str(tmp_path)).data_identity()
    identity["preprocess"] = {}  # its keys are data.preprocess's, documented in conf/data/_base.yaml
    payload = full_payload(identity)
    assert {"breakdown", "plan_shift", "endpoint_spread", "plan", "trained_on"} <= set(payload)
    missing = sorted({k for k in key_names(payload) if not re.search(rf"\b{re.escape(k)}\b", section)})
    assert not missing, f"docs/design.md's metrics.json section does not name {missing}"

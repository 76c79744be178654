"""Reports: metrics.json, paper-format tables, figures and the `epn-report` sweep aggregator."""

from epn_lightning.report.metrics_json import build_metrics_json, read_metrics_json, write_metrics_json
from epn_lightning.report.sweep_rows import SweepRow
from epn_lightning.report.tables import ade_fde_table, rmse_table, table1, table4

__all__ = [
    "SweepRow",
    "ade_fde_table",
    "build_metrics_json",
    "read_metrics_json",
    "rmse_table",
    "table1",
    "table4",
    "write_metrics_json",
]

"""`epn-predict ckpt_path=CKPT [data=...] [scene.recording=R scene.frame=F scene.ego=ID] [plans=[...]]`.

Predicts every target of one scene under each plan (epn_lightning.predict) and writes, into
the run directory: predictions.csv (PREDICTION_COLUMNS), plans.csv (plans.py's CSV format, the
scene's frame), summary.json (the scene, its targets, the plans, and per target and plan the
shift of the predicted 5 s endpoints against the first plan) and scene.png, in
`outputs/predict/<data>/<the checkpoint's variant>/<date_time>_<pid>`. torch is imported inside
the functions that need it, so `--help` answers without it.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import hydra
from omegaconf import DictConfig

from epn_lightning.atomic import atomic_write_text
from epn_lightning.ckpt_variant import register_resolver
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.errors import ConfigValueError, choice_text, reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, fast_help
from epn_lightning.quiet import setup_console
from epn_lightning.schemas import validate_config

if TYPE_CHECKING:
    import numpy as np

    from epn_lightning.predict import Prediction, Scene

log = logging.getLogger(__name__)
register_resolver()  # ${epn_ckpt_variant:}: the run directory is named by the checkpoint's variant


def endpoint_shifts(prediction: Prediction) -> dict[str, dict[str, dict[str, float]]]:
    """target id -> plan -> mean over modes of (lateral, longitudinal) 5 s endpoint shift (m)
    against the first plan (the same latent draws, so the plan alone moves them)."""
    ends = prediction.trajectories[:, :, :, -1].mean(dim=2)  # (P, U, 2)
    shift = (ends - ends[:1]).numpy()  # (P, U, 2)
    return {
        str(target): {
            name: {"lateral_m": float(shift[p, u, 0]), "longitudinal_m": float(shift[p, u, 1])}
            for p, name in enumerate(prediction.plan_names)
        }
        for u, target in enumerate(prediction.target_ids)
    }


def build_summary(
    scene: Scene, prediction: Prediction, picked: bool, ckpt: str, variant: str, sources: dict[str, str]
) -> dict[str, Any]:
    """summary.json: the scene, the targets, the plans and the endpoint shifts."""
    targets = [
        {
            "target_id": target,
            "x_m": float(scene.origin[u, 0]),
            "y_m": float(scene.origin[u, 1]),
            "speed_mps": float(scene.batch.hist_speed[u, -1]),
            "relation": RELATION_NAMES[int(scene.batch.relation[u])],
        }
        for u, target in enumerate(scene.target_ids)
    ]
    ego = scene.ego_hist[-1]
    return {
        "scene": {
            "recording": scene.recording,
            "frame": scene.frame,
            "ego": scene.ego_id,
            "ego_x_m": float(ego[0]),
            "ego_y_m": float(ego[1]),
            "ego_speed_mps": scene.ego_speed,
            "split": scene.split,
            "auto_picked": picked,
            "rate_hz": scene.rate_hz,
        },
        "model": {"ckpt_path": ckpt, "variant": variant, "protocol": prediction.protocol},
        "modes": int(prediction.trajectories.shape[2]),
        "targets": targets,
        "plans": [{"name": name, "source": sources[name]} for name in prediction.plan_names],
        "endpoint_shift_5s": {"reference_plan": prediction.plan_names[0], **endpoint_shifts(prediction)},
    }


def choose_scene(cfg: DictConfig, arrays: dict[str, np.ndarray]) -> tuple[Scene, bool]:
    """The configured scene, or the auto-picked one when scene.frame and scene.ego are both null."""
    from epn_lightning.predict import Scene, SceneError, pick_scene

    s = cfg.scene
    if (s.frame is None) != (s.ego is None):
        raise SceneError("give both scene.frame and scene.ego, or neither (auto-pick)")
    if s.frame is None:
        recording, frame, ego = pick_scene(arrays, str(s.split), s.recording)
        log.info(
            "auto-picked the %s-split scene with the most targets: "
            "scene.recording=%s scene.frame=%d scene.ego=%d",
            s.split,
            recording,
            frame,
            ego,
        )
        return Scene.from_arrays(arrays, recording, frame, ego), True
    if s.recording is None:
        names = [str(n) for n in arrays["recording_names"]]
        if len(names) != 1:
            raise SceneError(f"scene.recording is needed: the data has {names}")
        recording = names[0]
    else:
        recording = str(s.recording)
    return Scene.from_arrays(arrays, recording, int(s.frame), int(s.ego)), False


def check_k(k: Any) -> int | None:
    """`k`: null or an integer in 1..MAX_K, else ConfigValueError (before any work)."""
    from epn_lightning.predict import MAX_K

    if k is None:
        return None
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_K:
        raise ConfigValueError(
            "k",
            f"null (as trained) or an integer in 1..{MAX_K}",
            k,
            hint="k latent samples per target; the memory needed grows with plans x targets x k",
        )
    return k


def run(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Everything `epn-predict` does; returns summary.json's content."""
    from hydra.utils import instantiate

    from epn_lightning.plans import PLANS, read_plans_csv, write_plans_csv
    from epn_lightning.predict import PRECISIONS, Predictor, scene_plans

    precision = str(cfg.get("precision", "32-true"))
    if precision not in PRECISIONS:
        raise ConfigValueError("precision", " or ".join(map(repr, PRECISIONS)), precision)
    k = check_k(cfg.get("k"))
    names = [str(n) for n in cfg.plans]
    unknown = [n for n in names if n not in PLANS]
    if unknown:
        raise ConfigValueError("plans", "plan rules, " + choice_text(PLANS), unknown[0])
    predictor = Predictor.from_checkpoint(Path(cfg.ckpt_path), cfg.device, precision)
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    scene, picked = choose_scene(cfg, datamodule.arrays)
    try:
        plans = scene_plans(scene, names, float(cfg.lane_width_m))
    except ValueError as error:  # plan 'recorded' on a scene without a recorded future
        raise ConfigValueError("plans", "plan rules this scene can follow", names, hint=str(error)) from None
    sources = {name: "rule" for name in names}
    if cfg.plans_csv is not None:
        own = read_plans_csv(Path(cfg.plans_csv), predictor.future_steps)
        clash = sorted(set(own) & set(plans))
        if clash:
            raise ConfigValueError(
                "plans_csv", f"plan names other than those in `plans` ({names})", clash, hint="rename them"
            )
        plans.update(own)
        sources.update({name: str(cfg.plans_csv) for name in own})
    if not plans:
        raise ConfigValueError("plans", "at least one plan: plans=[...] and/or plans_csv=FILE", names)
    prediction = predictor.predict(scene, plans, k=k, seed=cfg.seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = prediction.to_frame()
    atomic_write_text(out_dir / "predictions.csv", table.to_csv(index=False, float_format="%.4f", na_rep=""))
    write_plans_csv(out_dir / "plans.csv", plans)
    summary = build_summary(scene, prediction, picked, str(cfg.ckpt_path), predictor.module.variant, sources)
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    from epn_lightning.report.scene_figure import plot_scene

    plot_scene(out_dir / "scene.png", scene, prediction)
    log.info(
        "%d targets x %d plans x %d modes written to %s",
        scene.num_targets,
        len(plans),
        prediction.trajectories.shape[2],
        out_dir,
    )
    return summary


@fast_help
@hydra.main(config_path=CONFIG_DIR, config_name="predict", version_base="1.3")
@reports_user_errors("epn-predict")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    setup_console("epn-predict")  # warnings as `epn-predict: warning: ...` lines
    validate_config(cfg)

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    summary = run(cfg, out_dir)  # a SceneError, QueryError or bad file: one `epn-predict: error:` line
    print(json.dumps(summary["scene"], indent=2))


if __name__ == "__main__":
    main()

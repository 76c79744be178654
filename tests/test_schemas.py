"""Variants are their conf/model files; the model, data and trainer groups
have schemas, so a wrong value is refused, with its key, before any data is read."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from epn_lightning.conf_path import group_options
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.errors import ConfigValueError
from epn_lightning.hydra_app import CONFIG_DIR
from epn_lightning.models.baselines import BaselineConfig
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.variants import VARIANTS, NetConfig, load_variants
from epn_lightning.schemas import GPU_ACCELERATORS, validate_config

CONF = Path(CONFIG_DIR)
MODELS = group_options("model")
DATASETS = group_options("data")
TRAINERS = sorted(p.stem for p in (CONF / "trainer").glob("*.yaml"))
NO_DATA = "data.root=/nonexistent/epn-data"  # reading any data would fail on this


def composed(*overrides: str, config_name: str = "train"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)  # paths interpolate ${hydra:...}
    return cfg


@pytest.mark.parametrize("model", MODELS)
def test_every_model_config_composes_and_validates(model: str) -> None:
    cfg = composed(f"model={model}", NO_DATA)
    validate_config(cfg)
    assert cfg.model.variant == model and cfg.model.label == VARIANTS[model].label


@pytest.mark.parametrize("data", DATASETS)
@pytest.mark.parametrize("trainer", TRAINERS)
def test_every_data_and_trainer_config_composes_and_validates(data: str, trainer: str) -> None:
    """Every combination validates; one that needs a GPU is refused, naming the accelerator, on a
    machine without one."""
    cfg = composed(f"data={data}", f"trainer={trainer}")
    if str(cfg.trainer.accelerator) in GPU_ACCELERATORS and not torch.cuda.is_available():
        with pytest.raises(ConfigValueError, match="config trainer.accelerator: expected an accelerator"):
            validate_config(cfg)
        return
    validate_config(cfg)


REFUSED_VALUES: list[tuple[str, str]] = [
    ("model.protocol=most_likey", "config model.protocol"),
    ("model.selection=rmse", "config model.selection"),
    ("model.k=0", "config model.k"),
    ("model.sigma_t=-1", "config model.sigma_t"),
    ("model.recon_weight=-1", "config model.recon_weight"),
    ("model.loss_axis_weights=[1.0,0.0]", "config model.loss_axis_weights"),
    ("model.head.correction=no", "config model.head.correction"),
    ("model.net.residual_prior=cv", "config model.net.residual_prior"),
    ("model.net.plan_frame=egoo", "config model.net.plan_frame"),
    ("model.net.plan_conditioning=acausal", "config model.net.plan_conditioning"),
    ("model.net.plan_fusion=direct", "config model.net.plan_fusion"),
    ("data.preprocess.kinematics=smooth", "config data.preprocess.kinematics"),
    ("data.preprocess.grid.kind=lanes", "config data.preprocess.grid.kind"),
    ("data.preprocess.split_by=times", "config data.preprocess.split_by"),
    ("data.preprocess.sample_rate_hz=3", "config data.preprocess.sample_rate_hz"),
    ("data.preprocess.split=[0.7,0.2,0.2]", "config data.preprocess.split"),
    ("data.preprocess.grid.rows=0", "config data.preprocess.grid.rows"),
    ("data.batch_size=0", "config data.batch_size"),
    ("trainer.checkpoint_every_n_steps=0", "config trainer.checkpoint_every_n_steps"),
    ("trainer.max_epochs=-3", "config trainer.max_epochs"),
]


@pytest.mark.parametrize(("override", "key"), REFUSED_VALUES)
def test_a_wrong_value_is_refused_with_its_key_before_any_data_is_read(override: str, key: str) -> None:
    cfg = composed(override, NO_DATA)
    with pytest.raises(ConfigValueError, match=key.replace(".", r"\.")):
        validate_config(cfg)


def test_the_sample_rate_check_knows_each_datasets_frame_rate() -> None:
    validate_config(composed("data=ngsim", "data.preprocess.sample_rate_hz=2.5"))  # 10 / 2.5 = 4
    validate_config(composed("data=highd", "data.preprocess.sample_rate_hz=12.5"))  # 25 / 12.5 = 2
    with pytest.raises(ConfigValueError, match="divides ngsim's frame rate of 10 Hz"):
        validate_config(composed("data=ngsim", "data.preprocess.sample_rate_hz=4"))


@pytest.mark.parametrize(
    "override",
    ["model.k=6.5", "model.history_steps=abc", "data.preprocess.split_seed=x", "model.net.cv_residual=maybe"],
)
def test_a_value_of_the_wrong_type_fails_at_compose(override: str) -> None:
    with pytest.raises(ConfigCompositionException, match=override.split("=")[0].replace(".", r"\.")):
        composed(override)


def test_a_misspelt_key_fails_at_compose() -> None:
    for override in ("model.kk=3", "data.preprocess.histroy_steps=3", "trainer.max_epoch=3"):
        with pytest.raises(ConfigCompositionException):
            composed(override)


def test_the_console_script_refuses_at_the_door(tmp_path: Path) -> None:
    """Through `python -m epn_lightning.train`, from a fresh directory: exit 2, one line naming
    the key, no traceback, and nothing read from the (missing) data directory."""
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "epn_lightning.train",
            "model.sigma_t=-1",
            NO_DATA,
            f"hydra.run.dir={tmp_path}/run",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "HYDRA_FULL_ERROR": "", "EPN_DEBUG": ""},
        timeout=300,
    )
    assert result.returncode == 2, result.stderr[-3000:]
    assert "epn-train: error: config model.sigma_t: expected a latent std >= 0, found -1.0" in result.stderr
    assert "Traceback" not in result.stderr and "nonexistent" not in result.stderr


def test_each_default_is_written_once_in_the_yaml() -> None:
    """The Python defaults are the YAML's values, read from it: NetConfig, PreprocessConfig,
    BaselineConfig and TrajectoryModule's arguments equal the composed config."""
    cfg = composed()
    assert NetConfig().to_dict() == OmegaConf.to_container(cfg.model.net)
    preprocess = OmegaConf.to_container(cfg.data.preprocess)
    assert PreprocessConfig().to_dict() == {**preprocess, "split": tuple(preprocess["split"])}
    model = TrajectoryModule("epn")
    for key in (
        "k",
        "sigma_t",
        "kl_weight",
        "recon_weight",
        "correction_detach",
        "lr",
        "selection",
    ):
        assert model.hparams[key] == cfg.model[key], key
    assert model.hparams.loss_axis_weights == list(cfg.model.loss_axis_weights)
    assert (model.hparams.history_steps, model.hparams.future_steps) == (15, 25)  # the paper's T_h, T_f
    baseline = OmegaConf.to_container(composed("model=plan_following").model.baseline)
    assert BaselineConfig.from_dict(baseline) == BaselineConfig()


def test_variants_are_read_from_their_files(tmp_path: Path) -> None:
    """A new conf/model file is a new variant (no Python table to extend); its spec builds."""
    for name in ("_base", "epn"):
        (tmp_path / f"{name}.yaml").write_text((CONF / "model" / f"{name}.yaml").read_text())
    (tmp_path / "epn_position_only.yaml").write_text(
        "defaults: [_base, _self_]\nvariant: epn_position_only\nlabel: EPN (position only)\nrow: 12\n"
        "inputs: {speed: false, accel: false, plan: true}\n"
        "head: {_target_: epn_lightning.models.heads.EndpointHead, correction: false}\nprotocol: best_of_k\n"
    )
    variants = load_variants(tmp_path)
    assert list(variants) == ["epn", "epn_position_only"]
    spec = variants["epn_position_only"]
    assert (spec.head_name, spec.correction, spec.use_speed, spec.use_plan) == (
        "endpoint",
        False,
        False,
        True,
    )
    model = TrajectoryModule(**spec.as_config())
    assert model.label == "EPN (position only)" and model.network.head.correction is None
    speed_keys = {key for key in TrajectoryModule("epn_r").state_dict() if ".speed." in key}
    assert speed_keys and not speed_keys & set(model.state_dict())  # no speed stream encoded


def test_the_sweep_and_the_tables_derive_from_conf_model() -> None:
    sweep = OmegaConf.load(CONF / "experiment" / "ablation.yaml")
    assert sweep.hydra.sweeper.params.model.startswith("glob(")
    assert list(VARIANTS) == sorted(MODELS, key=lambda name: VARIANTS[name].row)
    assert [VARIANTS[name].row for name in VARIANTS] == list(range(1, len(VARIANTS) + 1))


def test_a_plan_prior_without_the_plan_input_is_refused_at_the_door() -> None:
    """validate_config refuses model=epn_no_plan with the newell prior, naming the key."""
    from epn_lightning.errors import ConfigValueError

    cfg = composed("model=epn_no_plan", "model.net.residual_prior=newell", NO_DATA)
    with pytest.raises(
        ConfigValueError, match="model.net.residual_prior: expected a prior that does not read"
    ):
        validate_config(cfg)
    validate_config(composed("model=epn", "model.net.residual_prior=newell", NO_DATA))
    # 3 s = 15 steps at 5 Hz: no ego position that long ago in a 15-step history
    for model, prior in (("epn", "newell"), ("newell_following", "constant_velocity")):
        cfg = composed(
            f"model={model}", f"model.net.residual_prior={prior}", "model.net.newell_delay_s=3.0", NO_DATA
        )
        with pytest.raises(ConfigValueError, match="model.net.newell_delay_s: expected a delay shorter than"):
            validate_config(cfg)

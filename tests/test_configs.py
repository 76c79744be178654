"""Every config composes; bad keys fail before work starts."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from epn_lightning.conf_path import group_options
from epn_lightning.hydra_app import CONFIG_DIR

CONF = Path(CONFIG_DIR)
MODELS = group_options("model")
DATASETS = group_options("data")
TRAINERS = sorted(p.stem for p in (CONF / "trainer").glob("*.yaml"))
LOGGERS = sorted(p.stem for p in (CONF / "logger").glob("*.yaml"))


def compose_train(overrides: list[str], config_name: str = "train"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides, return_hydra_config=True)


def test_every_group_has_options() -> None:
    assert {"highd", "ngsim", "highd_sim_eval"} <= set(DATASETS)
    assert {"cpu", "gpu", "ddp", "ddp_sim"} <= set(TRAINERS)
    assert {"epn", "epn_r", "pcs_lstm", "pcs_lstm_v", "pcs_lstm_va", "pcs_lstm_vam"} <= set(MODELS)
    assert {"constant_velocity", "cs_lstm", "epn_no_plan", "lane_keeping", "plan_following"} <= set(MODELS)


PAPER_PREPROCESS = {
    "history_steps": 15,
    "future_steps": 25,
    "sample_rate_hz": 5.0,
    "target_area_length_ft": 200.0,
    "target_area_width_ft": 35.0,
    "max_targets": 8,
    "max_targets_adjacent_lane": 3,
    "grid": {"kind": "metric", "rows": 25, "cols": 5, "cell_length_ft": 8.0, "cell_width_ft": 7.0},
    "kinematics": "raw",
    "savgol_window": 15,
    "savgol_order": 3,
    "lane_change_window_s": 4.0,
    "brake_ratio": 0.8,
    "brake_past_s": 3.0,
    "brake_future_s": 5.0,
    "split": [0.7, 0.1, 0.2],
    "split_seed": 0,
    "split_by": "vehicle",
}
"""The preprocessing every data config resolved to before the configs shared conf/data/_base.yaml."""

DATAMODULE = "epn_lightning.data.datamodule."
EXPECTED_DATA = {
    "highd": {"_target_": DATAMODULE + "HighDDataModule", "name": "highd", "root": None},
    "ngsim": {"_target_": DATAMODULE + "NGSIMDataModule", "name": "ngsim", "root": None},
    "highd_interaction": {
        "_target_": DATAMODULE + "HighDDataModule",
        "name": "highd",
        "root": {"_target_": DATAMODULE + "bundled_root", "dataset": "highd-interaction"},
    },
    "ngsim_interaction": {
        "_target_": DATAMODULE + "NGSIMDataModule",
        "name": "ngsim",
        "root": {"_target_": DATAMODULE + "bundled_root", "dataset": "ngsim-interaction"},
    },
    "highd_counterfactual": {
        "_target_": DATAMODULE + "HighDDataModule",
        "name": "highd",
        "root": {"_target_": DATAMODULE + "bundled_root", "dataset": "highd-counterfactual"},
        "preprocess": {"split": [0.0, 0.5, 0.5]},
    },
    "ngsim_counterfactual": {
        "_target_": DATAMODULE + "NGSIMDataModule",
        "name": "ngsim",
        "root": {"_target_": DATAMODULE + "bundled_root", "dataset": "ngsim-counterfactual"},
        "preprocess": {"split": [0.0, 0.5, 0.5]},
    },
    "highd_sim_eval": {
        "_target_": DATAMODULE + "HighDDataModule",
        "name": "highd",
        "root": "/srv/epn/data/sim/highd-eval",
        "preprocess": {"split": [0.0, 0.0, 1.0]},
    },
}


def expected_data(data: str) -> dict:
    """The resolved `data` block of `data` under PINNED: its own datamodule and root, the shared
    loader settings and the paper's preprocessing (the sim-eval preset: every vehicle in test)."""
    own = dict(EXPECTED_DATA[data])
    return {
        **own,
        "cache_dir": "/srv/cache",
        "batch_size": 64,
        "num_workers": 0,
        "pin_memory": False,
        "shuffle_seed": 7,
        "sampler": "group_target",
        "limit_samples": None,
        "test_plan": "recorded",
        "counterfactual_mix": [],
        "counterfactual_repeat": 1,
        "preprocess": {**PAPER_PREPROCESS, **own.get("preprocess", {})},
    }


PINNED = ["paths.root_dir=/srv/epn", "paths.cache_dir=/srv/cache", "seed=7"]
"""Overrides that make the data block resolve to fixed values."""


def assert_model_reads_the_data_shape(cfg: DictConfig) -> None:
    assert cfg.model.future_steps == cfg.data.preprocess.future_steps == 25
    assert cfg.model.history_steps == 15
    resolved = OmegaConf.to_container(cfg.model, resolve=True)
    assert resolved["grid_rows"] == 25 and resolved["grid_cols"] == 5


@pytest.mark.parametrize("model", MODELS)
def test_every_model_config_composes_and_resolves(model: str) -> None:
    """Every model; it sets no data key (so every model x data pair composes as the two do alone)."""
    cfg = compose_train([f"model={model}", *PINNED])
    assert cfg.model.variant == model
    assert OmegaConf.to_container(cfg.data, resolve=True) == expected_data("highd")
    assert_model_reads_the_data_shape(cfg)


@pytest.mark.parametrize("data", DATASETS)
def test_every_data_config_composes_and_resolves(data: str) -> None:
    """Every data config resolves to the values it had before the configs shared
    conf/data/_base.yaml, and the model reads its sample shape."""
    cfg = compose_train([f"data={data}", *PINNED])
    assert OmegaConf.to_container(cfg.data, resolve=True) == expected_data(data)
    assert data.startswith(cfg.data.name)  # highd_sim_eval reads highD files
    assert_model_reads_the_data_shape(cfg)


@pytest.mark.parametrize("trainer", TRAINERS)
@pytest.mark.parametrize("logger", LOGGERS)
def test_trainer_and_logger_groups_compose(trainer: str, logger: str) -> None:
    cfg = compose_train([f"trainer={trainer}", f"logger={logger}"])
    assert cfg.trainer._target_ == "lightning.pytorch.trainer.Trainer"
    assert cfg.trainer.max_epochs == 15
    if trainer == "ddp_sim":
        assert cfg.trainer.strategy == "ddp_spawn" and cfg.trainer.devices == 2


def test_paper_defaults() -> None:
    cfg = compose_train([])
    pre = cfg.data.preprocess
    assert (pre.history_steps, pre.future_steps, pre.sample_rate_hz) == (15, 25, 5.0)
    assert (pre.grid.rows, pre.grid.cols, pre.grid.cell_length_ft, pre.grid.cell_width_ft) == (
        25,
        5,
        8.0,
        7.0,
    )
    assert cfg.data.batch_size == 64
    assert cfg.model.k == 6 and cfg.model.sigma_t == 1.3 and cfg.model.lr == 1e-3
    assert cfg.model.net.encoder_hidden == 64 and cfg.model.net.decoder_hidden == 128


def test_experiment_ablation_sweeps_every_variant() -> None:
    """The sweep globs the model group, as Hydra's sweeper expands it: every variant file, no
    schema (`_schema` is in the group's ConfigStore part) and no `_base`."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    cfg = compose_train(["experiment=ablation"])
    override = OverridesParser.create().parse_override(f"model={cfg.hydra.sweeper.params.model}")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        options = GlobalHydra.instance().config_loader().get_group_options("model")
    assert {"_base", "_schema"} <= set(options)
    swept = override.value().filter(options)
    assert sorted(swept) == MODELS
    assert cfg.task_name == "ablation"


def test_debug_and_launchers_compose() -> None:
    cfg = compose_train(["debug=fast"])
    assert cfg.trainer.limit_train_batches == 5
    cfg = compose_train(["hydra/launcher=joblib"])
    assert "joblib" in cfg.hydra.launcher._target_.lower()
    cfg = compose_train(["hydra/launcher=slurm"])
    assert "slurm" in cfg.hydra.launcher._target_.lower() and cfg.hydra.launcher.timeout_min == 720


def test_eval_config_composes() -> None:
    cfg = compose_train(["ckpt_path=/tmp/x.ckpt", "data=ngsim"], config_name="eval")
    assert cfg.ckpt_path == "/tmp/x.ckpt" and cfg.data.name == "ngsim"


def test_unknown_key_fails_at_composition() -> None:
    with pytest.raises(Exception, match="no_such_key"):
        compose_train(["data.no_such_key=1"])


def test_plan_is_a_setting_of_train_and_eval() -> None:
    """`make ablation ARGS="plan=brake"` = epn-train --multirun experiment=ablation plan=brake."""
    assert compose_train([]).plan == "recorded"
    assert compose_train(["experiment=ablation", "plan=brake"]).plan == "brake"
    assert compose_train(["plan=brake"]).data.test_plan == "brake"  # the test loader's plan
    assert compose_train(["plan=constant_velocity"], config_name="eval").plan == "constant_velocity"


def test_prepare_train_and_eval_share_the_cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With EPN_ROOT set, epn-prepare writes the cache that epn-train and epn-eval read, and its
    run log goes under the same outputs directory."""
    monkeypatch.setenv("EPN_ROOT", str(tmp_path / "root"))
    monkeypatch.delenv("EPN_CACHE_DIR", raising=False)
    expected = tmp_path / "root" / ".cache" / "epn"
    configs = {
        "prepare": compose_train([], config_name="prepare"),
        "train": compose_train([]),
        "eval": compose_train(["ckpt_path=x"], config_name="eval"),
    }
    for name, cfg in configs.items():
        HydraConfig.instance().set_config(cfg)
        assert (cfg.paths.cache_dir, cfg.data.cache_dir) == (str(expected), str(expected)), name
    HydraConfig.instance().set_config(configs["prepare"])
    log_dir = tmp_path / "root" / "outputs" / "prepare" / "highd"
    assert configs["prepare"].hydra.run.dir.startswith(str(log_dir))


@pytest.mark.parametrize(
    ("experiment", "switches"),
    [
        ("plan_informed", (0.1, "newell", "residual", "grid_direct")),
        ("plan_deviation", (0.1, "lane_keeping", "ego_deviation", "grid_direct")),
    ],
)
def test_experiment_plan_configs_set_the_plan_switches(experiment: str, switches: tuple) -> None:
    """experiment=plan_informed = the four overrides of docs/results.md, experiment=plan_deviation
    its three (kl_weight, residual_prior, plan_frame, plan_fusion); without them the plan switches
    are the paper's and the prior is lane keeping with a decaying lateral velocity."""
    cfg = compose_train([f"experiment={experiment}"])
    net = cfg.model.net
    assert (cfg.model.kl_weight, net.residual_prior, net.plan_frame, net.plan_fusion) == switches
    assert cfg.model.variant == "epn" and cfg.task_name == experiment and net.plan_gain is False
    assert net.plan_conditioning == "paper"  # as the settings were measured
    plain = compose_train([]).model
    assert (plain.kl_weight, plain.net.residual_prior, plain.net.plan_frame, plain.net.lateral_decay_s) == (
        0.01,
        "lane_keeping",
        "target",
        1.2,
    )
    assert (plain.net.plan_gain, plain.net.newell_reaction_fixed) == (False, True)  # the reaction alone
    assert (net.newell_reaction_fixed, net.reaction_free_path) == (False, "prior")  # as measured


def test_epn_conditions_causally_and_epn_paper_as_the_paper_does() -> None:
    """The default EPN conditions time-causally, through Krauss's reaction; model=epn_paper is
    the model with the paper's conditioning and the learnt gain on the deviation only (its row of
    the ablation, as measured). experiment=causal is the previous
    default (the candidate of docs/results.md's causal comparison); experiment=causal_informed
    is experiment=plan_informed with causal conditioning."""
    plain, paper = compose_train([]).model, compose_train(["model=epn_paper"]).model
    assert plain.net.plan_conditioning == "time_causal" and paper.net.plan_conditioning == "paper"
    assert (plain.net.plan_gain_signal, plain.net.reaction_model) == ("both", "krauss")
    learnt = {"plan_gain", "newell_reaction_fixed", "krauss_headroom_mps", "reaction_free_path"}
    paper_changes = {"plan_conditioning", "plan_gain_signal", "reaction_model", *learnt}  # as measured
    assert {k for k in plain.net if plain.net[k] != paper.net[k]} == paper_changes
    assert (paper.net.plan_gain_signal, paper.net.reaction_model) == ("deviation", "newell")
    assert paper.label == "EPN (paper conditioning)"
    assert (paper.inputs, paper.head) == (plain.inputs, plain.head)
    causal = compose_train(["experiment=causal"]).model
    assert (causal.net.plan_conditioning, causal.net.plan_gain_signal) == ("causal", "deviation")
    assert {k for k in plain.net if plain.net[k] != causal.net[k]} == paper_changes
    informed = compose_train(["experiment=plan_informed"]).model
    both = compose_train(["experiment=causal_informed"])
    assert both.task_name == "causal_informed" and both.model.net.plan_conditioning == "causal"
    assert informed.net.plan_conditioning == "paper"  # as it was measured
    assert {k for k in informed.net if informed.net[k] != both.model.net[k]} == {"plan_conditioning"}


def test_the_default_reads_the_plan_through_the_reaction_alone_and_learnt_gain_is_the_earlier() -> None:
    """The default EPN (and experiment=causal_rule, which states it) has no learnt plan gain:
    Krauss's reaction added at gain 1 with 1.5 m/s of headroom on the network's own path; the
    model builds and its plan path has no gain. experiment=learnt_gain is the earlier default:
    the gain on both signals, no fixed reaction, the prior as the free path."""
    from epn_lightning.models import TrajectoryModule

    plain, rule = compose_train([]).model, compose_train(["experiment=causal_rule"])
    assert rule.task_name == "causal_rule"
    assert {k for k in plain.net if plain.net[k] != rule.model.net[k]} == set()
    settings = ("plan_gain", "newell_reaction_fixed", "krauss_headroom_mps", "reaction_free_path")
    assert tuple(plain.net[k] for k in settings) == (False, True, 1.5, "network")
    assert (plain.net.plan_conditioning, plain.net.reaction_model) == ("time_causal", "krauss")
    module = TrajectoryModule("epn")
    assert module.network.plan.gain is None and module.network.plan.fixed_newell
    assert module.network.plan.krauss.headroom_mps == 1.5 and module.network.plan.network_free
    learnt = compose_train(["experiment=learnt_gain"])
    assert learnt.task_name == "learnt_gain"
    changed = {k: learnt.model.net[k] for k in plain.net if plain.net[k] != learnt.model.net[k]}
    assert changed == {
        "plan_gain": True,
        "newell_reaction_fixed": False,
        "krauss_headroom_mps": 0.0,
        "reaction_free_path": "prior",
    }
    earlier = TrajectoryModule("epn", net=dict(changed))
    assert earlier.network.plan.gain is not None and not earlier.network.plan.fixed_newell


def test_the_mix_experiment_is_causal_with_the_roots_make_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """experiment=causal_mix = the default EPN (time-causal, Krauss's reaction on the network's own
    path with 1.5 m/s of headroom) with the learnt plan gain on both signals instead of the
    reaction at gain 1, plus the counterfactual roots that `make simulate-counterfactual-train`
    writes under the launch directory's data/sim/."""
    from epn_lightning.data.datamodule import bundled_root
    from epn_lightning.errors import ConfigValueError
    from epn_lightning.schemas import validate_config

    monkeypatch.setenv("EPN_ROOT", str(tmp_path))
    plain, mixed = compose_train([]), compose_train(["experiment=causal_mix"])
    assert mixed.task_name == "causal_mix" and mixed.model.net.plan_conditioning == "time_causal"
    assert mixed.model.net.plan_gain_signal == "both" and mixed.model.net.newell_reaction_fixed is False
    assert mixed.model.net.reaction_model == "krauss"
    changed = {k: mixed.model.net[k] for k in plain.model.net if plain.model.net[k] != mixed.model.net[k]}
    assert changed == {"plan_gain": True, "newell_reaction_fixed": False}
    HydraConfig.instance().set_config(mixed)
    sim = tmp_path / "data" / "sim"
    assert list(mixed.data.counterfactual_mix) == [
        str(sim / "highd-interaction-counterfactual-9"),
        str(sim / "highd-interaction-counterfactual-10"),
    ]
    assert mixed.data.counterfactual_repeat > 1 and compose_train([]).data.counterfactual_mix == []
    with pytest.raises(ConfigValueError, match="data.counterfactual_mix"):
        validate_config(mixed)
    bundled = bundled_root("highd-counterfactual")
    validate_config(compose_train(["experiment=causal_mix", f"data.counterfactual_mix=[{bundled}]"]))

"""Checkpoints: finding them (`ckpt_path=last`), safe loading (`weights_only=True`), and clear
errors for checkpoints that are unreadable or belong to another model or other data."""

import re
from pathlib import Path
from typing import Any

import torch

from epn_lightning.data.datamodule import DATA_IDENTITY_KEY
from epn_lightning.errors import InputFileError, UserError
from epn_lightning.models.build import variant_spec
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.settings import shape_differences
from epn_lightning.runs import last_checkpoint

SAMPLE_SETTINGS: tuple[str, ...] = (
    "history_steps",
    "future_steps",
    "sample_rate_hz",
    "grid",
    "kinematics",
    "savgol_window",
    "savgol_order",
)
"""Preprocessing settings that change what a model's inputs mean: evaluation refuses a
checkpoint trained with other values (the other settings only choose which samples exist)."""


DATA_ORIGIN: tuple[str, ...] = ("dataset", "root")
"""Where the data come from: another origin is a note for epn-eval, a refusal for a resume
unless `resume.allow_other_data=true`."""


NET_SETTINGS_ADDED: dict[str, Any] = {
    "lateral_decay_s": 0.0,
    "follower_gate_lateral_m": None,
    "plan_gain": False,
    "plan_conditioning": "paper",
    "plan_gain_cut_in": False,
    "plan_gain_signal": "deviation",
    "newell_spacing_m": 7.5,
    "newell_reaction_fixed": False,
    "reaction_model": "newell",
    "krauss_tau_s": 1.0,
    "krauss_decel_mps2": 4.5,
    "krauss_accel_mps2": 2.6,
    "krauss_emergency_mps2": 9.0,
    "krauss_headroom_mps": 0.0,
    "reaction_free_path": "prior",
    "krauss_tau_learnt": False,
}
"""`model.net` settings added after checkpoints were first written, with the value that gives
what a checkpoint without them was trained with (the lateral position held; every follower
following; no plan gain, nor its cut-in term, its delayed term on the ego's deviation; every
target conditioned on the plan), so an older checkpoint predicts as it did."""


class CheckpointMismatchError(UserError, ValueError):
    """A checkpoint that cannot be read or does not fit the requested model or data."""


def resolve_checkpoint(ckpt_path: str, run_dirs: list[Path]) -> Path:
    """`last`: the first `<dir>/checkpoints/last.ckpt` of `run_dirs`; anything else a path.
    Raises InputFileError when no such file exists."""
    if ckpt_path == "last":
        candidates = [last_checkpoint(d) for d in run_dirs]
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        raise InputFileError(
            candidates[0],
            "the last.ckpt of a run (ckpt_path=last)",
            found="no such file"
            + (f" (nor {', '.join(map(str, candidates[1:]))})" if candidates[1:] else ""),
            hint="start inside the run's directory (epn-train: hydra.run.dir=<that run dir>) "
            "or pass ckpt_path=<path to a .ckpt>",
        )
    path = Path(ckpt_path)
    if not path.is_file():
        raise InputFileError(path, "a checkpoint file (ckpt_path)", found="no such file")
    return path


def inside_directory(path: str | Path, directory: str | Path, what: str) -> Path:
    """`path` resolved (symbolic links followed), if it lies inside `directory`; otherwise
    CheckpointMismatchError naming it. A resumed run trusts no path its checkpoint names before
    this check: a crafted state could point at any file to load or delete."""
    resolved = Path(path).resolve()
    if not resolved.is_relative_to(Path(directory).resolve()):
        raise CheckpointMismatchError(
            path,
            f"{what} inside {directory}",
            found="a path outside it",
            hint="a checkpoint names only files of its own run; resume from a last.ckpt this "
            "project wrote, in its own run directory",
        )
    return resolved


UNSAFE_PICKLE = re.compile(r"Unsupported global: (GLOBAL \S+)")
"""What torch's weights-only unpickler says of an object it will not build (a class, a function)."""
ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")


def load_failure(error: Exception) -> tuple[str, str]:
    """(found, hint) of a checkpoint torch.load(weights_only=True) refused: a pickled object that
    is not tensors and plain values (code is never run: torch's advice to load it with
    weights_only=False is left out), or a file that is not a whole checkpoint."""
    text = ANSI_ESCAPE.sub("", str(error))
    unsafe = UNSAFE_PICKLE.search(text)
    if unsafe is not None:
        return (
            f"a pickled object that is not tensors and plain values ({unsafe.group(1).rstrip('.')})",
            "epn-lightning checkpoints hold only those; this file was written by other code or "
            "crafted, and is never unpickled: use a checkpoint written by epn-train",
        )
    found = f"{type(error).__name__}: {text}".splitlines()[0][:200]
    return (
        found,
        "a truncated file (a run killed while writing, a partial copy) or another format cannot be loaded",
    )


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The whole checkpoint, loaded with `weights_only=True` (no pickled code runs)."""
    if not path.is_file():
        raise InputFileError(path, "a checkpoint file", found="no such file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        found, hint = load_failure(error)
        raise CheckpointMismatchError(
            path, "a loadable epn-lightning checkpoint", found=found, hint=hint
        ) from error
    if not isinstance(checkpoint, dict):
        raise CheckpointMismatchError(path, "a checkpoint dictionary", found=type(checkpoint).__name__)
    return checkpoint


def hyperparameters(path: Path, checkpoint: dict[str, Any]) -> dict[str, Any]:
    hparams = checkpoint.get("hyper_parameters")
    if not isinstance(hparams, dict) or "variant" not in hparams:
        raise CheckpointMismatchError(
            path,
            "epn-lightning hyperparameters (variant, data shape)",
            found="no epn-lightning hyperparameters",
        )
    return hparams


def read_hyperparameters(path: Path) -> dict[str, Any]:
    """The hyperparameters stored in a checkpoint, loaded with `weights_only=True`."""
    return hyperparameters(path, read_checkpoint(path))


def data_identity(checkpoint: dict[str, Any]) -> dict[str, Any] | None:
    """What the checkpoint's model was trained on (`TrajectoryDataModule.data_identity`), or
    None for checkpoints written before it was recorded."""
    for value in checkpoint.values():
        if isinstance(value, dict) and isinstance(value.get(DATA_IDENTITY_KEY), dict):
            return value[DATA_IDENTITY_KEY]
    return None


def _flat(settings: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in settings.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def compare_data(
    trained: dict[str, Any], evaluated: dict[str, Any], now: str = "evaluating on"
) -> tuple[list[str], list[str]]:
    """(refusals, notes) between two data identities: a refusal for each SAMPLE_SETTINGS value
    that differs; a note for another dataset, root, split or other preprocessing setting.
    `now` words the other side of a dataset or root note (`resuming on`)."""
    refusals, notes = [], []
    for key in DATA_ORIGIN:
        if trained.get(key) != evaluated.get(key):
            notes.append(f"{key}: trained on {trained.get(key)!r}, {now} {evaluated.get(key)!r}")
    old = _flat({**trained.get("preprocess", {}), **trained.get("split", {})})
    new = _flat({**evaluated.get("preprocess", {}), **evaluated.get("split", {})})
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            line = f"data.preprocess.{key}: trained with {old.get(key)!r}, data config {new.get(key)!r}"
            (refusals if key.split(".")[0] in SAMPLE_SETTINGS else notes).append(line)
    return refusals, notes


def check_resume_data(
    path: Path, trained: dict[str, Any] | None, current: dict[str, Any], allow_other_data: bool
) -> list[str]:
    """The notes to warn about when resuming `path` (trained on `trained`) on `current`.

    Another sample setting (compare_data's refusals) is always refused; another dataset or root,
    split or other preprocessing setting is refused unless `allow_other_data`. Each difference
    is named. A checkpoint that does not record its data gives one note."""
    if trained is None:
        return [f"{path} does not record its training data (written before epn-lightning stored it)"]
    refusals, notes = compare_data(trained, current, now="resuming on")
    mix, mix_now = trained.get("counterfactual_mix"), current.get("counterfactual_mix")
    if mix != mix_now:
        notes.append(f"data.counterfactual_mix: trained with {mix!r}, data config {mix_now!r}")
    if refusals:
        raise CheckpointMismatchError(
            path,
            "a checkpoint to resume trained with the data config's sample settings",
            found="; ".join(refusals),
            hint="set these data.preprocess values as in the run's .hydra/config.yaml",
        )
    if notes and not allow_other_data:
        raise CheckpointMismatchError(
            path,
            "a checkpoint to resume trained on the same data",
            found="; ".join(notes),
            hint="resume with the run's data settings, or set resume.allow_other_data=true to "
            "continue training on other data",
        )
    return notes


def check_resume_model(path: Path, checkpoint: dict[str, Any], variant: str, state: dict[str, Any]) -> None:
    """Refuse resuming `path` into another variant, or into a model whose parameters differ in
    name or shape from the checkpoint's (another net setting): CheckpointMismatchError naming them."""
    hparams = hyperparameters(path, checkpoint)
    if hparams["variant"] != variant:
        raise CheckpointMismatchError(
            path,
            f"a checkpoint of the model to resume ({variant!r})",
            found=f"a checkpoint of {hparams['variant']!r}",
            hint=f"resume with model={hparams['variant']}, or start a new run for {variant!r}",
        )
    stored = checkpoint.get("state_dict")
    if not isinstance(stored, dict):
        raise CheckpointMismatchError(path, "a checkpoint with a state_dict", found="none")
    shape = {key: tuple(getattr(value, "shape", ())) for key, value in stored.items()}
    wanted = {key: tuple(value.shape) for key, value in state.items()}
    problems = [f"{key} missing" for key in sorted(set(wanted) - set(shape))]
    problems += [f"{key} unexpected" for key in sorted(set(shape) - set(wanted))]
    problems += [
        f"{key}: checkpoint {list(shape[key])}, model {list(wanted[key])}"
        for key in sorted(set(shape) & set(wanted))
        if shape[key] != wanted[key]
    ]
    if problems:
        shown = "; ".join(problems[:4]) + (f"; and {len(problems) - 4} more" if len(problems) > 4 else "")
        raise CheckpointMismatchError(
            path,
            f"the parameters of the {variant!r} model to resume",
            found=shown,
            hint="resume with the model settings of the run's .hydra/config.yaml",
        )


def check_compatible(
    path: Path, hparams: dict[str, Any], data_shape: dict[str, Any], variant: str | None
) -> None:
    """Raise CheckpointMismatchError naming every setting that differs."""
    problems = shape_differences(hparams, data_shape, theirs="data config")
    if variant is not None and hparams["variant"] != variant:
        problems.insert(0, f"variant: checkpoint {hparams['variant']!r}, requested {variant!r}")
    if problems:
        raise CheckpointMismatchError(
            path, "a checkpoint of the requested configuration", found="; ".join(problems)
        )


def load_module(
    path: Path, data_shape: dict[str, Any] | None = None, variant: str | None = None
) -> TrajectoryModule:
    """The TrajectoryModule of `path` (loaded with `weights_only=True`), after checking that it
    is an epn-lightning checkpoint that fits `data_shape` (and `variant`, if given)."""
    checkpoint = read_checkpoint(path)
    hparams = hyperparameters(path, checkpoint)
    check_compatible(path, hparams, data_shape or {}, variant)
    return TrajectoryModule.load_from_checkpoint(
        path,
        map_location="cpu",
        weights_only=True,
        net=net_settings_as_trained(hparams),
        **spec_with_legacy_switches(hparams),
    )


def spec_with_legacy_switches(hparams: dict[str, Any]) -> dict[str, Any]:
    """The spec keys (inputs, head, protocol) of a checkpoint whose `model.switches` (use_speed,
    use_accel, use_plan, correction, protocol; since removed) overrode its variant's, with those
    switches folded in; {} for a checkpoint without switches."""
    switches = dict(hparams.get("switches") or {})
    if not switches:
        return {}
    given = {key: hparams.get(key) for key in ("label", "row", "inputs", "head", "protocol")}
    spec = variant_spec(str(hparams["variant"]), given).as_config()
    inputs = dict(spec["inputs"])
    for stream in ("speed", "accel", "plan"):
        if f"use_{stream}" in switches:
            inputs[stream] = bool(switches[f"use_{stream}"])
    head = dict(spec["head"])
    if "correction" in switches:
        head["correction"] = bool(switches["correction"])
    return {"inputs": inputs, "head": head, "protocol": switches.get("protocol", spec["protocol"])}


def net_settings_as_trained(hparams: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint's `net` settings, with NET_SETTINGS_ADDED filled in where it has none."""
    net = dict(hparams.get("net") or {})
    return {**{key: value for key, value in NET_SETTINGS_ADDED.items() if key not in net}, **net}

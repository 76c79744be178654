"""Training samplers: the grouped shuffle keeps a target row's samples together."""

import numpy as np

from epn_lightning.data.sampler import EpochShuffleSampler, GroupedShuffleSampler


def _runs(groups: np.ndarray, order: list[int]) -> int:
    """Number of maximal runs of equal group ids along `order`."""
    along = groups[order]
    return int(1 + (along[1:] != along[:-1]).sum())


def test_grouped_shuffle_is_a_permutation_with_each_group_contiguous() -> None:
    groups = np.array([5, 3, 5, 9, 3, 5, 1, 9, 1, 1])
    sampler = GroupedShuffleSampler(groups, seed=2)
    order = list(sampler)
    assert sorted(order) == list(range(10))
    assert _runs(groups, order) == 4  # groups 1, 3, 5, 9: one run each


def test_grouped_shuffle_depends_on_seed_and_epoch_only() -> None:
    groups = np.repeat(np.arange(50), 3)
    first = GroupedShuffleSampler(groups, seed=1)
    again = GroupedShuffleSampler(groups, seed=1)
    assert list(first) == list(again)
    first.set_epoch(1)
    assert list(first) != list(again)
    again.set_epoch(1)
    assert list(first) == list(again)


def test_plain_shuffle_scatters_groups() -> None:
    groups = np.repeat(np.arange(50), 3)
    assert _runs(groups, list(EpochShuffleSampler(150, seed=1))) > 100


def test_cpu_precision_default_follows_the_cpus_bfloat16_units(monkeypatch) -> None:
    """trainer=cpu resolves precision to bf16-mixed only with AMX tiles and AVX-512 BF16."""
    import torch
    from hydra import compose, initialize_config_dir

    from epn_lightning.hydra_app import CONFIG_DIR, cpu_default_precision

    for amx, avx, expected in (
        (True, True, "bf16-mixed"),
        (False, True, "32-true"),
        (True, False, "32-true"),
    ):
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda amx=amx: amx)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda avx=avx: avx)
        assert cpu_default_precision() == expected
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose("train", overrides=["paths.root_dir=/tmp", "paths.output_dir=/tmp/run"])
        assert cfg.trainer.precision == expected and cfg.data.sampler == "group_target"

"""The sampler of an exactly resumed epoch."""

from epn_lightning.data.resume import ResumeSampler, consumed_batches
from epn_lightning.data.sampler import EpochShuffleSampler


def test_resumed_epoch_skips_what_was_consumed_then_shuffles_as_before() -> None:
    reference = EpochShuffleSampler(50, seed=3)
    resumed = ResumeSampler(EpochShuffleSampler(50, seed=3), resume_epoch=1, skip=20)
    assert len(resumed) == 50
    for epoch in (1, 2):
        reference.set_epoch(epoch)
        resumed.set_epoch(epoch)
        expected = list(reference)
        assert list(resumed) == (expected[20:] if epoch == 1 else expected)
    reference.set_epoch(1)
    resumed.set_epoch(1)
    assert list(resumed) == list(reference)  # the skip applies to the first pass only


def test_no_trainer_means_no_resume() -> None:
    assert consumed_batches(None) == (0, 0)

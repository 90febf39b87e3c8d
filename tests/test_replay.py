"""The SIL buffer and the pure-torch prioritised sampler."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

from torchrl_hrl.data import TorchPrioritizedSampler, make_sil_buffer
from torchrl_hrl.data import sil_buffer as sil_buffer_module
from torchrl_hrl.data.sil_buffer import make_prioritized_sampler, prioritized_sampler_backend


def _transitions(n, start=0):
    return TensorDict({"x": torch.arange(start, start + n)}, [n])


@pytest.fixture
def fresh_backend_choice():
    prioritized_sampler_backend.cache_clear()
    yield
    prioritized_sampler_backend.cache_clear()


def _torchrl_sampler_loads():
    try:
        PrioritizedSampler(1, alpha=1.0, beta=1.0)
    except RuntimeError:
        return False
    return True


def test_auto_backend_is_the_one_that_loads_here():
    expected = "torchrl" if _torchrl_sampler_loads() else "torch"
    assert prioritized_sampler_backend() == expected
    sampler_type = PrioritizedSampler if expected == "torchrl" else TorchPrioritizedSampler
    assert isinstance(make_sil_buffer(capacity=8, batch_size=2).sampler, sampler_type)


def test_auto_backend_falls_back_when_the_extension_is_missing(monkeypatch, fresh_backend_choice):
    class MissingExtension:
        def __init__(self, *args, **kwargs):
            raise RuntimeError("SumSegmentTreeFp32 is not available. See warning above.")

    monkeypatch.setattr(sil_buffer_module, "PrioritizedSampler", MissingExtension)
    assert prioritized_sampler_backend() == "torch"
    assert isinstance(make_sil_buffer(capacity=8).sampler, TorchPrioritizedSampler)


def test_auto_backend_takes_torchrl_when_it_loads(monkeypatch, fresh_backend_choice):
    class LoadingSampler(TorchPrioritizedSampler):
        pass

    monkeypatch.setattr(sil_buffer_module, "PrioritizedSampler", LoadingSampler)
    assert prioritized_sampler_backend() == "torchrl"
    assert isinstance(make_sil_buffer(capacity=8).sampler, LoadingSampler)


@pytest.mark.skipif(_torchrl_sampler_loads(), reason="torchrl's extension loads here")
def test_explicit_torchrl_backend_raises_where_the_extension_is_missing():
    with pytest.raises(RuntimeError, match="SumSegmentTree"):
        make_prioritized_sampler(8, alpha=0.6, beta=0.1, backend="torchrl")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"backend": "numpy"}, "backend"),
        ({"capacity": 0}, "capacity"),
        ({"batch_size": 0}, "batch_size"),
        ({"alpha": -1.0}, "alpha"),
        ({"beta": -0.5}, "beta"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_sil_buffer(**{"backend": "torch", **kwargs})


def test_defaults_follow_the_sil_paper():
    buffer = make_sil_buffer(backend="torch")
    assert buffer.sampler.alpha == 0.6 and buffer.sampler.beta == 0.1
    assert buffer.storage.max_size == 10_000
    assert buffer._batch_size == 512


def test_sampling_is_proportional_to_priority_to_the_alpha():
    torch.manual_seed(0)
    buffer = make_sil_buffer(capacity=8, batch_size=40_000, alpha=0.5, backend="torch")
    buffer.extend(_transitions(3))
    buffer.update_priority(torch.arange(3), torch.tensor([1.0, 4.0, 0.0]))
    counts = torch.bincount(buffer.sample()["x"], minlength=3).float() / 40_000
    # p^0.5 = 1, 2, ~0: probabilities 1/3, 2/3, ~0
    torch.testing.assert_close(counts, torch.tensor([1 / 3, 2 / 3, 0.0]), atol=0.01, rtol=0)


def test_importance_weights_as_computed_by_hand():
    buffer = make_sil_buffer(capacity=8, batch_size=64, alpha=0.5, beta=0.5, backend="torch")
    buffer.extend(_transitions(2))
    buffer.update_priority(torch.arange(2), torch.tensor([1.0, 4.0]))
    sample = buffer.sample()
    # P = 1/3, 2/3 and N = 2: (N P)^-0.5 = (2/3)^-0.5, (4/3)^-0.5; divided by the max -> 1, 2^-0.5
    expected = torch.where(sample["x"] == 0, 1.0, 2.0**-0.5)
    torch.testing.assert_close(sample["priority_weight"], expected)
    torch.testing.assert_close(sample["index"], sample["x"])


def test_new_transitions_enter_with_the_largest_priority_seen():
    buffer = make_sil_buffer(capacity=8, batch_size=4, alpha=1.0, backend="torch")
    buffer.extend(_transitions(2))
    buffer.update_priority(torch.arange(2), torch.tensor([0.5, 3.0]))
    buffer.extend(_transitions(2, start=2))
    assert buffer.sampler.default_priority == 3.0
    torch.testing.assert_close(
        buffer.sampler.state_dict()["weights"][:4], torch.tensor([0.5, 3.0, 3.0, 3.0])
    )


def test_overwritten_slots_get_the_default_priority_again():
    buffer = make_sil_buffer(capacity=2, batch_size=4, alpha=1.0, backend="torch")
    buffer.extend(_transitions(2))
    buffer.update_priority(torch.arange(2), torch.tensor([0.0, 2.0]))
    buffer.extend(_transitions(1, start=2))  # overwrites slot 0
    assert buffer.sampler.state_dict()["weights"][0].item() == pytest.approx(2.0)


def test_scalar_priority_and_negative_indices():
    sampler = TorchPrioritizedSampler(4, alpha=1.0, beta=0.0)
    sampler.update_priority(torch.tensor([0, -1, 2]), 2.0)
    torch.testing.assert_close(sampler.state_dict()["weights"], torch.tensor([2.0, 0.0, 2.0, 0.0]))
    with pytest.raises(ValueError, match="priority"):
        sampler.update_priority(torch.tensor([0, 1]), torch.tensor([1.0, 2.0, 3.0]))


def test_empty_and_multidimensional_storages_are_refused():
    sampler = TorchPrioritizedSampler(4, alpha=1.0, beta=0.0)
    with pytest.raises(RuntimeError, match="empty"):
        sampler.sample(LazyTensorStorage(4), 2)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(4, ndim=2), sampler=sampler, batch_size=2
    )
    buffer.extend(TensorDict({"x": torch.zeros(2, 3)}, [2, 3]))
    with pytest.raises(ValueError, match="1-D storage"):
        buffer.sample()


def test_state_dict_round_trip_restores_the_priorities():
    buffer = make_sil_buffer(capacity=8, batch_size=16, backend="torch")
    buffer.extend(_transitions(5))
    buffer.update_priority(torch.arange(5), torch.tensor([0.1, 0.2, 5.0, 0.0, 1.0]))
    restored = make_sil_buffer(capacity=8, batch_size=16, backend="torch")
    restored.load_state_dict(buffer.state_dict())
    assert len(restored) == 5
    torch.testing.assert_close(
        restored.sampler.state_dict()["weights"], buffer.sampler.state_dict()["weights"]
    )
    assert restored.sampler.default_priority == 5.0
    torch.manual_seed(3)
    expected = buffer.sample()
    torch.manual_seed(3)
    torch.testing.assert_close(restored.sample(), expected)


def test_dumps_and_loads(tmp_path):
    buffer = make_sil_buffer(capacity=8, batch_size=4, backend="torch")
    buffer.extend(_transitions(3))
    buffer.update_priority(torch.arange(3), torch.tensor([1.0, 0.0, 2.0]))
    buffer.dumps(tmp_path)
    restored = make_sil_buffer(capacity=8, batch_size=4, backend="torch")
    restored.loads(tmp_path)
    torch.testing.assert_close(
        restored.sampler.state_dict()["weights"], buffer.sampler.state_dict()["weights"]
    )
    assert restored.sampler.default_priority == 2.0


def test_an_empty_first_batch_extends_the_lazy_storage_by_nothing():
    """The relabeller's output of a batch in which no segment ended, before any other."""
    buffer = make_sil_buffer(capacity=10, batch_size=2)
    assert buffer.extend(TensorDict({"sil_return": torch.zeros(0, 1)}, [0])).numel() == 0
    assert len(buffer) == 0
    buffer.extend(TensorDict({"sil_return": torch.ones(3, 1)}, [3]))
    assert len(buffer) == 3 and buffer.sample()["sil_return"].shape == (2, 1)

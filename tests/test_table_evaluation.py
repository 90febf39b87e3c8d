"""Table evaluation of the option networks: the same function as row-by-row evaluation.

A large batch is evaluated as a table of options over every input value: the registered options
or the batch's distinct ones (``WorkerConfig.table_evaluation``). These tests hold every way to
the same outputs and gradients, for every architecture and input, and check when ``"auto"``
takes which way.
"""

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict

from torchrl_hrl.objectives import make_worker_a2c_loss
from torchrl_hrl.options import OptionRegistry, OptionWorkers, StackedLinear, WorkerConfig
from torchrl_hrl.options.stacked import StackedMLP

CONFIGS = [
    WorkerConfig(architecture="separate"),
    WorkerConfig(architecture="multihead"),
    WorkerConfig(architecture="multihead", trunk_sharing="global"),
    WorkerConfig(architecture="separate", use_stage=True),
    WorkerConfig(architecture="multihead", use_stage=True, trunk_layers=2, head_layers=2),
]


def registry():
    """Exploration options of the four regions (ids 0..3), then six navigation options: 0->1 (4),
    0->2 (5), 1->0 (6), 2->3 (7), 3->0 (8), 3->1 (9). Ten registered options."""
    registry = OptionRegistry(num_regions=4, capacity=16)
    registry.register_navigation(torch.tensor([0, 0, 1, 2, 3, 3]), torch.tensor([1, 2, 0, 3, 0, 1]))
    return registry


def workers(config, mode):
    torch.manual_seed(0)
    config = replace(config, table_evaluation=mode)
    return OptionWorkers(registry(), config, num_cells=16, num_actions=4)


def batch(size=300, options=(4, 5, 7, 9)):
    generator = torch.Generator().manual_seed(1)
    option = torch.tensor(options)[torch.randint(len(options), (size,), generator=generator)]
    cell = torch.randint(16, (size,), generator=generator)
    stage = torch.randint(3, (size,), generator=generator)
    return cell, option, stage


def outputs_and_gradients(network, cell, option, stage):
    out = network(cell, option, stage)
    weights = torch.linspace(-1, 1, out.numel()).view_as(out)
    (out * weights).sum().backward()
    return out.detach(), [parameter.grad for parameter in network.parameters()]


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("mode", ["registered", "distinct"])
@pytest.mark.parametrize("shape", [(300,), (20, 15)])
def test_tables_and_rows_give_the_same_outputs_and_gradients(config, mode, shape):
    cell, option, stage = (x.view(shape) for x in batch())
    for network in ("policy_network", "value_network"):
        rows = outputs_and_gradients(getattr(workers(config, "rows"), network), cell, option, stage)
        table = outputs_and_gradients(getattr(workers(config, mode), network), cell, option, stage)
        assert rows[0].shape == (*shape, 4 if network == "policy_network" else 1)
        torch.testing.assert_close(table[0], rows[0], atol=1e-5, rtol=1e-5)
        for table_grad, rows_grad in zip(table[1], rows[1], strict=True):
            torch.testing.assert_close(table_grad, rows_grad, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("config", CONFIGS[:3])
@pytest.mark.parametrize("mode", ["registered", "distinct"])
def test_tables_give_absent_options_zero_gradient_and_exploration_zero_output(config, mode):
    network = workers(config, mode).policy_network
    cell, option, stage = batch(options=(0, 5, 9))  # exploration 0, navigation 5 and 9
    out = network(cell, option, stage)
    assert torch.equal(out[option == 0], torch.zeros(int((option == 0).sum()), 4))
    out.square().sum().backward()
    for layer in network.head.layers:
        rows = layer.weight.grad.flatten(1).abs().sum(1).nonzero().flatten().tolist()
        assert rows == [1, 5]  # the layers of ids 5 and 9: exploration ids 0..3 have none


@pytest.mark.parametrize("mode", ["registered", "distinct"])
def test_tables_are_rows_under_vmap(mode, monkeypatch):
    """Under vmap the table's size cannot be read (the distinct options are data, and TorchRL
    vmaps over stacked copies of the registry's buffers too): rows, with the same result."""
    calls = count_table_calls(monkeypatch)
    network = workers(CONFIGS[1], mode).value_network
    cell, option, _ = batch()
    stacked_cells, stacked_options = torch.stack([cell, cell.flip(0)]), torch.stack([option] * 2)
    mapped = torch.vmap(network)(stacked_cells, stacked_options)
    assert calls == []
    torch.testing.assert_close(mapped[0], network(cell, option), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(mapped[1], network(cell.flip(0), option), atol=1e-5, rtol=1e-5)
    assert calls  # the unmapped calls were tables


@pytest.mark.parametrize("config", CONFIGS[:3])
def test_a2c_loss_is_the_same_with_tables(config):
    """TorchRL's functional A2CLoss: the actor on the batch (a table) and GAE's vmapped critic
    over copies of the parameters and buffers (rows)."""
    cell, option, _ = (x.view(6, 50) for x in batch())
    ended = (torch.arange(50) % 5 == 4).expand(6, 50).unsqueeze(-1)
    data = TensorDict(
        {
            "local_cell": cell,
            "option": option,
            "next": {
                "local_cell": cell.roll(1, -1),
                "option": option,
                "worker_reward": torch.linspace(-1, 1, 300).view(6, 50, 1),
                "option_end": ended,
                "option_terminated": ended.clone(),
            },
        },
        [6, 50],
    )
    results = []
    for mode in ("rows", "auto"):
        workers_ = workers(config, mode)
        with torch.no_grad():
            torch.manual_seed(2)
            sampled = workers_.actor(data.clone())
        losses = make_worker_a2c_loss(workers_.actor, workers_.value)(sampled)
        total = sum(value for key, value in losses.items() if key.startswith("loss_"))
        total.backward()
        results.append((total.detach(), [p.grad for p in workers_.parameters()]))
    torch.testing.assert_close(results[1][0], results[0][0], atol=1e-5, rtol=1e-5)
    for table_grad, rows_grad in zip(results[1][1], results[0][1], strict=True):
        torch.testing.assert_close(table_grad, rows_grad, atol=1e-5, rtol=1e-5)


def count_table_calls(monkeypatch):
    """Records the option index of every table evaluation of a trunk or head."""
    calls = []
    original = StackedMLP.forward_blocks

    def counting(self, x, index):
        calls.append(index if isinstance(index, slice) else index.tolist())
        return original(self, x, index)

    monkeypatch.setattr(StackedMLP, "forward_blocks", counting)
    return calls


def test_auto_takes_the_smallest_table_that_has_no_more_rows_than_the_batch(monkeypatch):
    calls = count_table_calls(monkeypatch)
    # 10 registered options, the first 4 exploration (zeros, outside the table), 16 cells
    network = workers(CONFIGS[0], "auto").policy_network
    network(*batch(size=96, options=(4, 5, 7, 9))[:2])  # 6 x 16 rows: the registered table
    assert calls == [slice(0, 6), slice(0, 6)]  # trunk and head: the layers of ids 4..9
    calls.clear()
    network(*batch(size=95, options=(4, 5, 7, 9))[:2])  # 4 x 16 rows: the distinct options
    assert calls == [[0, 1, 3, 5], [0, 1, 3, 5]]
    calls.clear()
    network(*batch(size=63, options=(4, 5, 7, 9))[:2])  # a 64-row table for 63 rows
    network(*batch(size=31, options=(4,))[:2])  # fewer rows than twice the inputs: no unique
    assert calls == []


def test_auto_leaves_a_small_batch_to_rows_without_reading_the_registry_count(monkeypatch):
    network = workers(CONFIGS[0], "auto").policy_network
    expected = network(*batch(size=31)[:2])

    def unread(self):
        raise AssertionError("a collector-sized batch read the registry's count")

    monkeypatch.setattr(OptionRegistry, "num_options", property(unread))
    torch.testing.assert_close(network(*batch(size=31)[:2]), expected)


def test_rows_and_tables_can_be_forced(monkeypatch):
    calls = count_table_calls(monkeypatch)
    workers(CONFIGS[0], "rows").policy_network(*batch()[:2])
    assert calls == []
    workers(CONFIGS[0], "registered").policy_network(*batch(size=3)[:2])
    workers(CONFIGS[0], "distinct").policy_network(*batch(size=3, options=(7,))[:2])
    assert calls == [slice(0, 6), slice(0, 6), [3], [3]]  # layers: ids less the 4 exploration


def test_unknown_table_evaluation_raises():
    with pytest.raises(ValueError, match="table_evaluation"):
        WorkerConfig(table_evaluation="sometimes")


@pytest.mark.parametrize("multi_hot_input", [False, True])
def test_stacked_linear_blocks_apply_each_block_its_layer(multi_hot_input):
    torch.manual_seed(0)
    layer = StackedLinear(count=5, in_features=6, out_features=3, multi_hot_input=multi_hot_input)
    index = torch.tensor([4, 0, 2])
    if multi_hot_input:
        positions = torch.tensor([[0, 5], [2, 3], [1, 1]])  # shared by every block
        blocks = layer.forward_blocks(positions, index)
        rows = [layer(positions, torch.full((3,), i)) for i in index.tolist()]
        every_input = layer.forward_blocks(None, index)
        one_hot = [layer(torch.arange(6).unsqueeze(-1), torch.full((6,), i)) for i in index]
        torch.testing.assert_close(every_input, torch.stack(one_hot))
    else:
        x = torch.randn(3, 7, 6)
        blocks = layer.forward_blocks(x, index)
        rows = [layer(x[u], torch.full((7,), i)) for u, i in enumerate(index.tolist())]
    torch.testing.assert_close(blocks, torch.stack(rows))

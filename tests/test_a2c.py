"""TorchRL's A2CLoss on the worker MDP, training the fixed-capacity option networks in place."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_hrl.objectives import make_worker_a2c_loss
from torchrl_hrl.options import OptionRegistry, OptionWorkers, WorkerConfig


def _workers(architecture):
    """Exploration 0..3 (the registry's own), navigation 0 -> 1 (4), 0 -> 2 (5), 1 -> 0 (6);
    slot 7 unused."""
    torch.manual_seed(0)
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry.register_navigation(torch.tensor([0, 0, 1]), torch.tensor([1, 2, 0]))
    config = WorkerConfig(architecture=architecture, trunk_sharing="region")
    return OptionWorkers(registry, config, num_cells=16, num_actions=4)


def _batch(option_rows=((4, 4, 4), (6, 6, 6))):
    """Two env rows of three steps; each row runs one option that ends on its last step."""
    option = torch.tensor(option_rows)
    end = torch.tensor([[False, False, True]] * 2).unsqueeze(-1)
    return TensorDict(
        {
            "local_cell": torch.tensor([[0, 1, 2], [5, 6, 7]]),
            "option": option,
            "action": torch.tensor([[1, 1, 2], [3, 0, 3]]),
            "next": {
                "local_cell": torch.tensor([[1, 2, 3], [6, 7, 8]]),
                "option": option,
                "worker_reward": torch.where(end, 0.8, 0.0),
                "option_end": end,
                "option_terminated": end,
            },
        },
        [2, 3],
    )


def test_keys_and_estimator_follow_the_worker_mdp():
    workers = _workers("separate")
    loss = make_worker_a2c_loss(workers.actor, workers.value, gae_lambda=0.9)
    assert loss.tensor_keys.reward == "worker_reward"
    assert loss.tensor_keys.done == "option_end"
    assert loss.tensor_keys.terminated == "option_terminated"
    assert loss.entropy_coeff.item() == pytest.approx(0.001)  # the recipe's defaults
    assert loss.critic_coeff.item() == pytest.approx(0.5)
    assert loss.value_estimator.gamma.item() == pytest.approx(0.9)
    assert loss.value_estimator.lmbda.item() == pytest.approx(0.9)


def test_gae_stops_at_the_end_of_an_option():
    workers = _workers("separate")
    loss = make_worker_a2c_loss(workers.actor, workers.value, gae_lambda=1.0)
    data = _batch(((4, 4, 5), (6, 6, 6)))
    # in row 0 option 4 ends on step 1 and option 5 runs on step 2 with a large reward
    data["next", "option_end"][0, 1] = True
    data["next", "option_terminated"][0, 1] = True
    data["next", "option_end"][0, 2] = False
    data["next", "option_terminated"][0, 2] = False
    data["next", "worker_reward"][0, 2] = 100.0
    with torch.no_grad():
        loss.value_estimator(data, params=loss.critic_network_params.detach())
        value = workers.value(data.clone())["state_value"]
    # the ended step's advantage is its reward minus its value, whatever follows
    advantage = data["advantage"][0, 1]
    torch.testing.assert_close(advantage, data["next", "worker_reward"][0, 1] - value[0, 1])


@pytest.mark.parametrize("architecture", ["separate", "multihead"])
def test_an_optimiser_step_changes_exactly_the_option_slots_the_batch_used(architecture):
    workers = _workers(architecture)
    loss = make_worker_a2c_loss(workers.actor, workers.value)
    # the loss's functional parameters are views of the workers' own tensors
    loss_tensors = {p.data_ptr() for p in loss.parameters()}
    assert {p.data_ptr() for p in workers.parameters()} <= loss_tensors
    optimiser = torch.optim.Adam(loss.parameters(), lr=1e-2)
    before = {name: p.detach().clone() for name, p in workers.named_parameters()}

    out = loss(_batch())
    sum(value for key, value in out.items() if key.startswith("loss_")).backward()
    optimiser.step()

    used_options = {4 - 4, 6 - 4}  # the layers of ids 4 and 6: exploration ids 0..3 have none
    # multihead trunks are shared per start region: options 4 and 6 start in regions 0 and 1
    used_trunks = used_options if architecture == "separate" else {0, 1}
    for name, parameter in workers.named_parameters():
        changed = (parameter.detach() != before[name]).flatten(1).any(1)
        used = used_trunks if ".trunk." in name else used_options
        expected = torch.tensor([slot in used for slot in range(parameter.shape[0])])
        assert torch.equal(changed, expected), name

"""RelabeledValueLoss: TD targets on the worker MDP keys, target network, keys, reductions."""

import pytest
import torch
from option_tables import make_option_critic
from tensordict import TensorDict
from torchrl.objectives import HardUpdate, SoftUpdate

from torchrl_hrl.objectives import RelabeledValueLoss

# V(option, cell); V(0, 2) differs from V(1, 2) so a critic reading the wrong option on
# "next" would change the targets.
VALUES = {(0, 1): 0.3, (0, 2): 1.0, (1, 2): -5.0, (1, 0): 0.2, (2, 3): 0.4, (2, 1): 0.5}


def _critic(values=VALUES):
    critic = make_option_critic()
    with torch.no_grad():
        for (option, cell), value in values.items():
            critic.module.table[option, cell] = value
    return critic


def _batch(weights=None):
    """Three transitions: running, ended in success (no bootstrap), ended at the step limit."""
    data = TensorDict(
        {
            "option": torch.tensor([0, 1, 2]),
            "local_cell": torch.tensor([1, 0, 3]),
            "next": {
                "option": torch.tensor([0, 1, 2]),
                "local_cell": torch.tensor([2, 2, 1]),
                "worker_reward": torch.tensor([[0.5], [0.8], [-0.1]]),
                "option_end": torch.tensor([[False], [True], [True]]),
                "option_terminated": torch.tensor([[False], [True], [False]]),
            },
        },
        [3],
    )
    if weights is not None:
        data["priority_weight"] = torch.tensor(weights)
    return data


# TD(0) targets with gamma 0.9:
#   0.5 + 0.9 * V(0, 2) = 1.4;   0.8 (terminated);   -0.1 + 0.9 * V(2, 1) = 0.35
# against V(s) = 0.3, 0.2, 0.4: squared errors 1.21, 0.36, 0.0025.
SQUARED_ERRORS = torch.tensor([1.21, 0.36, 0.0025])


def test_td0_golden_values():
    out = RelabeledValueLoss(_critic(), gamma=0.9)(_batch())
    assert out["loss_value"].item() == pytest.approx(SQUARED_ERRORS.mean().item(), rel=1e-5)


@pytest.mark.parametrize("reduction", ["none", "mean", "sum"])
def test_reductions(reduction):
    out = RelabeledValueLoss(_critic(), gamma=0.9, reduction=reduction)(_batch())
    expected = {"none": SQUARED_ERRORS, "mean": SQUARED_ERRORS.mean(), "sum": SQUARED_ERRORS.sum()}
    torch.testing.assert_close(out["loss_value"], expected[reduction])


def test_importance_weights_as_computed_by_hand():
    out = RelabeledValueLoss(_critic(), gamma=0.9)(_batch(weights=[1.0, 0.5, 0.5]))
    # (1.0 * 1.21 + 0.5 * 0.36 + 0.5 * 0.0025) / 2.0
    assert out["loss_value"].item() == pytest.approx(1.39125 / 2.0, rel=1e-5)


def test_gradient_reaches_only_the_current_state_values():
    loss = RelabeledValueLoss(_critic(), gamma=0.9)
    loss(_batch())["loss_value"].backward()
    (grad,) = [p.grad for p in loss.critic_network_params.values(True, True)]
    # d/dV mean((y - V)^2) = -2 (y - V) / 3 at the current states; the targets are constants
    expected = torch.zeros(3, 4, 1)
    expected[0, 1] = -2 * 1.1 / 3
    expected[1, 0] = -2 * 0.6 / 3
    expected[2, 3] = -2 * -0.05 / 3
    torch.testing.assert_close(grad, expected)


def test_delayed_target_network_keeps_the_old_values():
    critic = _critic()
    loss = RelabeledValueLoss(critic, gamma=0.9, delay_value=True)
    updater = SoftUpdate(loss, tau=0.5)
    with torch.no_grad():
        critic.module.table[0, 2] = 3.0  # the online critic moves, the target copy does not
    out = loss(_batch())
    assert out["loss_value"].item() == pytest.approx(SQUARED_ERRORS.mean().item(), rel=1e-5)
    updater.step()
    # target V(0, 2) = 0.5 * 1.0 + 0.5 * 3.0 = 2.0: first target 0.5 + 0.9 * 2.0 = 2.3,
    # error (2.3 - 0.3)^2 = 4.0
    expected = (4.0 + 0.36 + 0.0025) / 3
    assert loss(_batch())["loss_value"].item() == pytest.approx(expected, rel=1e-5)
    online = RelabeledValueLoss(critic, gamma=0.9, delay_value=False)
    # without a target network: 0.5 + 0.9 * 3.0 = 3.2, error (3.2 - 0.3)^2 = 8.41
    expected = (8.41 + 0.36 + 0.0025) / 3
    assert online(_batch())["loss_value"].item() == pytest.approx(expected, rel=1e-5)


def test_td_lambda_on_a_time_contiguous_segment():
    # one option segment of two steps, [1, 2]: s0 -> s1 -> end (terminated)
    data = TensorDict(
        {
            "option": torch.tensor([[0, 0]]),
            "local_cell": torch.tensor([[1, 2]]),
            "next": {
                "option": torch.tensor([[0, 0]]),
                "local_cell": torch.tensor([[2, 3]]),
                "worker_reward": torch.tensor([[[0.5], [0.8]]]),
                "option_end": torch.tensor([[[False], [True]]]),
                "option_terminated": torch.tensor([[[False], [True]]]),
            },
        },
        [1, 2],
    )
    loss = RelabeledValueLoss(_critic(), gamma=0.9, critic_lambda=0.5)
    # G1 = 0.8; G0 = 0.5 + 0.9 * ((1 - 0.5) * V(0, 2) + 0.5 * G1) = 0.5 + 0.9 * 0.9 = 1.31
    # errors: (1.31 - V(0, 1)=0.3)^2 = 1.0201 and (0.8 - V(0, 2)=1.0)^2 = 0.04
    assert loss(data)["loss_value"].item() == pytest.approx((1.0201 + 0.04) / 2, rel=1e-5)


def test_set_keys_renames_and_rejects_unknown_keys():
    loss = RelabeledValueLoss(_critic(), gamma=0.9)
    loss.set_keys(reward="reward", done="done", terminated="terminated")
    data = _batch()
    for old, new in (
        ("worker_reward", "reward"),
        ("option_end", "done"),
        ("option_terminated", "terminated"),
    ):
        data.rename_key_(("next", old), ("next", new))
    assert loss(data)["loss_value"].item() == pytest.approx(SQUARED_ERRORS.mean().item(), rel=1e-5)
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(bootstrap="x")


def test_state_dict_round_trip():
    trained = RelabeledValueLoss(_critic(), gamma=0.9, delay_value=True)
    fresh = RelabeledValueLoss(make_option_critic(), gamma=0.9, delay_value=True)
    HardUpdate(fresh, value_network_update_interval=1)
    HardUpdate(trained, value_network_update_interval=1)
    fresh.load_state_dict(trained.state_dict())
    torch.testing.assert_close(fresh(_batch())["loss_value"], trained(_batch())["loss_value"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"reduction": "avg"}, "reduction"),
        ({"loss_function": "huber"}, "loss_function"),
        ({"gamma": 1.5}, "gamma"),
        ({"critic_lambda": -0.1}, "critic_lambda"),
        ({"use_prioritized_weights": 1}, "use_prioritized_weights"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RelabeledValueLoss(make_option_critic(), **kwargs)

"""SILLoss: golden values, gradient routing, keys, reductions, weights, state_dict."""

import math

import pytest
import torch
from option_tables import make_option_actor, make_option_critic
from tensordict import TensorDict

from torchrl_hrl.data import make_sil_buffer
from torchrl_hrl.objectives import SILLoss
from torchrl_hrl.options import OptionRegistry, OptionWorkers, WorkerConfig

LOG4 = math.log(4.0)


def _networks(values=None):
    """Uniform policy (zero logits) and a critic whose table holds ``values`` per row."""
    actor = make_option_actor()
    critic = make_option_critic()
    if values is not None:
        with torch.no_grad():
            for (option, cell), value in values.items():
                critic.module.table[option, cell] = value
    return actor, critic


# Three transitions of three different options; V(s) = 0.2, 0.8, 1.0 and R = 1.0, 0.5, 2.0,
# so the clipped advantages are A+ = 0.8, 0, 1.0.
CELLS = {(0, 1): 0.2, (2, 3): 0.8, (1, 0): 1.0}


def _batch(returns=(1.0, 0.5, 2.0), weights=None):
    data = TensorDict(
        {
            "option": torch.tensor([0, 2, 1]),
            "local_cell": torch.tensor([1, 3, 0]),
            "action": torch.tensor([2, 0, 3]),
            "sil_return": torch.tensor(returns).unsqueeze(-1),
        },
        [3],
    )
    if weights is not None:
        data["priority_weight"] = torch.tensor(weights)
    return data


def test_golden_values_and_diagnostics():
    loss = SILLoss(*_networks(CELLS))
    out = loss(_batch())
    # policy: mean(-log(1/4) * A+) = log 4 * (0.8 + 0 + 1.0) / 3
    assert out["loss_sil_policy"].item() == pytest.approx(LOG4 * 1.8 / 3, rel=1e-5)
    # value: 0.01 * mean(0.5 * A+^2) = 0.01 * 0.5 * (0.64 + 0 + 1.0) / 3
    assert out["loss_sil_value"].item() == pytest.approx(0.01 * 0.5 * 1.64 / 3, rel=1e-5)
    assert "loss_entropy" not in out.keys()
    torch.testing.assert_close(out["priority"], torch.tensor([0.8, 0.0, 1.0]))
    assert not out["priority"].requires_grad
    assert out["positive_advantage_fraction"].item() == pytest.approx(2 / 3)
    assert out["clipped_advantage_mean"].item() == pytest.approx(0.6)


def test_entropy_term_of_a_uniform_policy():
    loss = SILLoss(*_networks(CELLS), entropy_coeff=0.1)
    out = loss(_batch())
    # the entropy of a uniform distribution over 4 actions is log 4
    assert out["loss_entropy"].item() == pytest.approx(-0.1 * LOG4, rel=1e-5)


def test_importance_weights_as_computed_by_hand():
    loss = SILLoss(*_networks(CELLS))
    out = loss(_batch(weights=[0.5, 1.0, 1.0]))
    # weighted mean: log 4 * (0.5 * 0.8 + 1.0 * 0 + 1.0 * 1.0) / (0.5 + 1.0 + 1.0)
    assert out["loss_sil_policy"].item() == pytest.approx(LOG4 * 1.4 / 2.5, rel=1e-5)
    # 0.01 * (0.5 * 0.5 * 0.64 + 1.0 * 0.5 * 1.0) / 2.5
    assert out["loss_sil_value"].item() == pytest.approx(0.01 * 0.66 / 2.5, rel=1e-5)
    ignoring = SILLoss(*_networks(CELLS), use_prioritized_weights=False)
    unweighted = ignoring(_batch(weights=[0.5, 1.0, 1.0]))
    assert unweighted["loss_sil_policy"].item() == pytest.approx(LOG4 * 1.8 / 3, rel=1e-5)


@pytest.mark.parametrize(
    "reduction, policy, value",
    [
        ("mean", LOG4 * 1.8 / 3, 0.005 * 1.64 / 3),
        ("sum", LOG4 * 1.8, 0.005 * 1.64),
    ],
)
def test_reductions(reduction, policy, value):
    out = SILLoss(*_networks(CELLS), reduction=reduction)(_batch())
    assert out["loss_sil_policy"].item() == pytest.approx(policy, rel=1e-5)
    assert out["loss_sil_value"].item() == pytest.approx(value, rel=1e-5)


def test_reduction_none_keeps_one_loss_per_sample():
    out = SILLoss(*_networks(CELLS), reduction="none")(_batch(weights=[0.5, 1.0, 1.0]))
    torch.testing.assert_close(out["loss_sil_policy"], LOG4 * torch.tensor([0.5 * 0.8, 0.0, 1.0]))
    torch.testing.assert_close(out["loss_sil_value"], 0.005 * torch.tensor([0.5 * 0.64, 0.0, 1.0]))


def _grads(loss, term):
    actor_table, critic_table = loss.actor_network_params, loss.critic_network_params
    for params in (actor_table, critic_table):
        params.apply(lambda p: p.grad.zero_() if p.grad is not None else None)
    loss(_batch())[term].backward()
    (actor_grad,) = [p.grad for p in actor_table.values(True, True)]
    (critic_grad,) = [p.grad for p in critic_table.values(True, True)]
    return actor_grad, critic_grad


def test_policy_term_reaches_only_the_actor_and_value_term_only_the_critic():
    loss = SILLoss(*_networks(CELLS))
    actor_grad, critic_grad = _grads(loss, "loss_sil_policy")
    assert actor_grad.abs().sum() > 0
    assert critic_grad is None or critic_grad.abs().sum() == 0
    # only the rows of the positive-advantage samples get a policy gradient
    touched = actor_grad.abs().sum(-1) > 0
    expected = torch.zeros_like(touched)
    expected[0, 1] = expected[1, 0] = True
    assert torch.equal(touched, expected)

    loss = SILLoss(*_networks(CELLS))
    actor_grad, critic_grad = _grads(loss, "loss_sil_value")
    assert actor_grad is None or actor_grad.abs().sum() == 0
    # dL/dV = -0.01 * A+ / 3 at the two positive-advantage rows, 0 elsewhere
    expected = torch.zeros(3, 4, 1)
    expected[0, 1] = -0.01 * 0.8 / 3
    expected[1, 0] = -0.01 * 1.0 / 3
    torch.testing.assert_close(critic_grad, expected)


def test_entropy_term_reaches_only_the_actor():
    actor, critic = _networks(CELLS)
    with torch.no_grad():  # a non-uniform policy, so the entropy has a gradient
        actor.module[0].module.table.copy_(torch.randn_like(actor.module[0].module.table))
    loss = SILLoss(actor, critic, entropy_coeff=0.1)
    actor_grad, critic_grad = _grads(loss, "loss_entropy")
    assert actor_grad.abs().sum() > 0
    assert critic_grad is None or critic_grad.abs().sum() == 0


def test_all_negative_advantages_give_zero_loss_and_zero_gradient():
    loss = SILLoss(*_networks(CELLS), entropy_coeff=0.0)
    out = loss(_batch(returns=(-1.0, -2.0, 0.0)))
    total = out["loss_sil_policy"] + out["loss_sil_value"]
    assert total.item() == 0.0
    total.backward()
    for params in (loss.actor_network_params, loss.critic_network_params):
        for p in params.values(True, True):
            assert p.grad is not None and torch.isfinite(p.grad).all()
            assert p.grad.abs().sum() == 0
    assert out["positive_advantage_fraction"].item() == 0.0
    assert torch.equal(out["priority"], torch.zeros(3))


def test_functional_loss_trains_the_original_network():
    actor, critic = _networks(CELLS)
    loss = SILLoss(actor, critic)
    optim = torch.optim.SGD(loss.parameters(), lr=1.0)
    out = loss(_batch())
    (out["loss_sil_policy"] + out["loss_sil_value"]).backward()
    optim.step()
    assert critic.module.table[0, 1].item() == pytest.approx(0.2 + 0.01 * 0.8 / 3)
    assert actor.module[0].module.table[0, 1].abs().sum() > 0


def test_set_keys_renames_and_rejects_unknown_keys():
    loss = SILLoss(*_networks(CELLS))
    loss.set_keys(sil_return="return", priority_weight="_weight")
    data = _batch(weights=[0.5, 1.0, 1.0])
    data.rename_key_("sil_return", "return")
    data.rename_key_("priority_weight", "_weight")
    assert loss(data)["loss_sil_policy"].item() == pytest.approx(LOG4 * 1.4 / 2.5, rel=1e-5)
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(not_a_key="x")
    with pytest.raises(KeyError):
        loss(_batch())


def test_state_dict_round_trip():
    trained = SILLoss(*_networks(CELLS), entropy_coeff=0.1)
    fresh = SILLoss(*_networks(), entropy_coeff=0.1)
    fresh.load_state_dict(trained.state_dict())
    expected, got = trained(_batch()), fresh(_batch())
    for key in ("loss_sil_policy", "loss_sil_value", "loss_entropy", "priority"):
        torch.testing.assert_close(got[key], expected[key])


def test_return_must_match_the_critic_output_shape():
    loss = SILLoss(*_networks(CELLS))
    data = _batch()
    data["sil_return"] = data["sil_return"].squeeze(-1)
    with pytest.raises(ValueError, match="sil_return"):
        loss(data)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"reduction": "avg"}, "reduction"),
        ({"value_coeff": -1.0}, "value_coeff"),
        ({"use_prioritized_weights": "yes"}, "use_prioritized_weights"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SILLoss(*_networks(), **kwargs)


def test_one_sil_update_on_the_option_workers_through_the_buffer():
    """sample -> loss -> step -> update_priority with the real fixed-capacity workers."""
    torch.manual_seed(0)
    # exploration 0..3, navigation 0 -> 1 (4), 1 -> 0 (5), 2 -> 3 (6); slot 7 unused
    registry = OptionRegistry(num_regions=4, capacity=8)
    registry.register_navigation(torch.tensor([0, 1, 2]), torch.tensor([1, 0, 3]))
    workers = OptionWorkers(registry, WorkerConfig(), num_cells=16, num_actions=4)
    loss = SILLoss(workers.actor, workers.value)
    optimiser = torch.optim.Adam(loss.parameters(), lr=1e-2)
    buffer = make_sil_buffer(capacity=64, batch_size=32, backend="torch")
    n = 40
    buffer.extend(
        TensorDict(
            {
                "local_cell": torch.randint(16, (n,)),
                "option": 4 + torch.randint(2, (n,)),  # options 4 and 5 only
                "action": torch.randint(4, (n,)),
                "sil_return": torch.full((n, 1), 5.0),  # above every initial value
            },
            [n],
        )
    )
    before = {name: p.detach().clone() for name, p in workers.named_parameters()}
    sample = buffer.sample()
    out = loss(sample)
    (out["loss_sil_policy"] + out["loss_sil_value"]).backward()
    optimiser.step()
    buffer.update_priority(sample["index"], out["priority"])

    weights = buffer.sampler.state_dict()["weights"]
    torch.testing.assert_close(
        weights[sample["index"]], (out["priority"] + 1e-8).pow(0.6), rtol=1e-5, atol=1e-6
    )
    for name, parameter in workers.named_parameters():
        changed = (parameter.detach() != before[name]).flatten(1).any(1)
        # the layers of ids 4 and 5 (exploration ids 0..3 have none): the first two
        assert changed[:2].all() and not changed[2:].any(), name

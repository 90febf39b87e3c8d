"""Missing keys on the learner side: every module that reads a collected batch or a replay sample
names the keys it lacks, in one line (issue 27, item 5), instead of a NoneType error."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from torchrl_hrl.errors import MissingKeysError
from torchrl_hrl.experiment import KDTEnvConfig, TrainConfig, make_agent, make_env
from torchrl_hrl.experiment.build import make_losses, make_replay


@pytest.fixture(scope="module")
def run():
    """A real collected batch ``[4, 8]`` with its worker reward, and a replay sample."""
    torch.manual_seed(0)
    config = TrainConfig(env=KDTEnvConfig(size=8, num_envs=4), seed=0)
    agent = make_agent(config)
    collector = Collector(
        make_env(config),
        agent.policy,
        frames_per_batch=4 * 8,
        total_frames=4 * 8,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector)).clone()
    collector.shutdown()
    agent.discovery(batch)
    agent.worker_reward(batch)
    buffer, relabeler = make_replay(config, agent)
    buffer.extend(relabeler(batch.clone()))
    return agent, make_losses(config, agent), relabeler, batch, buffer.sample()


def without(data, key):
    data = data.clone()
    del data[key]
    return data


def check_names(error: pytest.ExceptionInfo, owner: str, key) -> None:
    message = str(error.value)
    assert message.startswith(f"{owner} needs [{key!r}] in its input tensordict.")
    assert "\n" not in message


@pytest.mark.parametrize("key", ["region", ("next", "region"), ("next", "event"), "stage"])
def test_option_discovery_names_a_missing_key(run, key):
    agent, *_, batch, _ = run
    with pytest.raises(MissingKeysError) as error:
        agent.discovery(without(batch, key))
    check_names(error, "OptionDiscovery", key)


@pytest.mark.parametrize("key", ["option", ("next", "option_end"), ("next", "event")])
def test_worker_reward_names_a_missing_key(run, key):
    agent, *_, batch, _ = run
    with pytest.raises(MissingKeysError) as error:
        agent.worker_reward(without(batch, key))
    check_names(error, "WorkerReward", key)


@pytest.mark.parametrize(
    "key", [("next", "option_end"), ("next", "option_return"), ("next", "terminated")]
)
def test_the_managers_completed_options_name_a_missing_key(run, key):
    agent, *_, batch, _ = run
    with pytest.raises(MissingKeysError) as error:
        agent.manager.completed_options(without(batch, key))
    check_names(error, "TabularManager.completed_options", key)


@pytest.mark.parametrize("key", [("next", "worker_reward"), "local_cell"])
def test_the_relabeller_names_a_missing_key(run, key):
    _, _, relabeler, batch, _ = run
    with pytest.raises(MissingKeysError) as error:
        relabeler(without(batch, key))
    check_names(error, "OptionSegmentRelabeler", key)


@pytest.mark.parametrize("key", ["sil_return", "action", "option"])
def test_the_sil_loss_names_a_missing_key(run, key):
    _, losses, _, _, sample = run
    with pytest.raises(MissingKeysError) as error:
        losses.sil(without(sample, key))
    check_names(error, "SILLoss", key)


@pytest.mark.parametrize("key", [("next", "worker_reward"), ("next", "local_cell")])
def test_the_relabelled_critic_names_a_missing_key(run, key):
    _, losses, _, _, sample = run
    with pytest.raises(MissingKeysError) as error:
        losses.critic(without(sample, key))
    check_names(error, "RelabeledValueLoss", key)


def test_every_key_missing_is_named_at_once(run):
    agent, *_, batch, _ = run
    bare = batch.exclude("region", "stage")
    with pytest.raises(MissingKeysError, match=r"needs \['region', 'stage'\]"):
        agent.discovery(bare)

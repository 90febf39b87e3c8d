"""The whole hierarchy composed by hand from the front door, top to bottom, in one file.

    python examples/compose_by_hand.py --episodes 1000 --seed 0

What ``recipes/train.py`` builds from its config (``torchrl_hrl.experiment.build``) and runs with
its trainer and learner (``torchrl_hrl.learner.HRLUpdater``), spelled out as CleanRL's ``ppo.py``
spells out PPO: the env stack, the hierarchy (registry, manager, workers, policy), the three
worker losses, Adam and the SIL buffer, the relabeller, a stock torchrl ``Collector``, and the
update in plain sight. Every value is the recipe's default (``torchrl_hrl/experiment/config.py``;
sources in docs/FIDELITY.md), passed explicitly: several constructors default to the thesis's or
TorchRL's values instead (worker gamma 0.99, entropy 0.01, critic weight 1,
``credit_exploration=False``). With the same seed it gives the recipe's episodes, step for step
(``recipes/train.py seed=S``: all 1000 episodes of seeds 0, 1 and 2 were compared; the test
compares the recipe's golden run).
"""

from __future__ import annotations

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType

from torchrl_hrl import (
    ConnectedRegionCompression,
    HierarchicalPolicy,
    KeyDoorTreasureEnv,
    OptionDiscovery,
    OptionKind,
    OptionRegistry,
    OptionRewards,
    OptionSegmentRelabeler,
    OptionTermination,
    OptionWorkers,
    RelabeledValueLoss,
    SILLoss,
    TabularManager,
    WorkerConfig,
    WorkerReward,
    keys,
    make_sil_buffer,
    make_worker_a2c_loss,
    option_state_primer,
)

SIZE, REGION_SIZE, NUM_ENVS = 8, 4, 16  # the thesis's 8x8 grid in 4x4 blocks; 16 grids at once
STEPS_PER_BATCH = 4  # env steps of every grid between two rounds of updates
OPTION_MAX_STEPS = 6  # an option ends after 6 steps ("steps per iteration" in the thesis)
MANAGER_GAMMA = WORKER_GAMMA = 0.9  # the worker's 0.9, not 0.99: docs/FIDELITY.md
LR, ADAM_EPS, MAX_GRAD_NORM = 7e-4, 1e-8, 0.5
SIL_UPDATES, CRITIC_UPDATES = 4, 1  # per round, from the SIL buffer


def main(episodes: int = 1000, seed: int = 0) -> list[dict]:
    """Train for ``episodes`` episodes; returns each finished episode's ``task_reward`` (key,
    door, goal: at most 3), ``steps``, ``solved`` and ``env_steps`` (frames so far)."""
    torch.manual_seed(seed)  # the one seed: networks and choices here, the layout in the env
    torch.set_num_threads(1)  # tiny networks: a second thread only adds overhead

    # ---- the hierarchy: options, the manager choosing them, the workers executing them
    # the compression maps a cell to (region, local cell); "connected" cuts each block into
    # the parts the walls leave connected, so a region never spans both rooms
    compression = ConnectedRegionCompression(size=SIZE, region_size=REGION_SIZE)
    # options are discovered, never enumerated: room for the most this env's rules can reveal
    # (per region 1 exploration + 4 navigation options, and 3 task events from 3 regions each)
    registry = OptionRegistry(
        num_regions=compression.num_regions,
        capacity=5 * compression.num_regions + 3 * 3,
        num_stages=3,  # need key, need door, door open
        num_events=3,  # key, door, goal
    )
    manager = TabularManager(  # epsilon-greedy SMDP Q-learning over (stage, region)
        registry,
        alpha=0.1,
        gamma=MANAGER_GAMMA,
        epsilon_init=0.995,
        epsilon_decay=0.95,
        epsilon_min=0.005,
        credit_exploration=True,  # an exploration option's outcome also credits the option
    )  # it stands for (the recipe's default; the constructor's is the thesis's False)
    # one policy MLP and one value MLP per option ("separate"), over the one-hot local cell;
    # "full" stores every option id's layers from the start (the recipe adds them as options
    # appear and refits Adam's state: faster on big grids, the same numbers)
    workers = OptionWorkers(
        registry,
        WorkerConfig(architecture="separate", hidden=64, option_storage="full"),
        num_cells=compression.cells_per_region,
        num_actions=4,  # north, east, south, west; key and door are taken on contact
    )
    # manager then worker, as one torchrl policy: the collector runs this very object, so a
    # Q-table update or a new option acts from the next step on
    policy = HierarchicalPolicy(manager, workers.actor)
    discovery = OptionDiscovery(registry)  # registers the options a batch reveals
    rewards = OptionRewards(success=0.8, wrong_region=-0.1, task_success=1.0)
    worker_reward = WorkerReward(registry, rewards=rewards)  # the worker MDP's reward

    # ---- the three worker losses, Adam, the SIL buffer and the relabeller that fills it
    a2c = make_worker_a2c_loss(  # on-policy, GAE cut at option ends
        workers.actor,
        workers.value,
        gamma=WORKER_GAMMA,
        gae_lambda=0.95,
        entropy_coeff=0.001,  # not 0.01, which keeps the sampled workers visibly random
        critic_coeff=0.5,
    )
    sil = SILLoss(  # imitate the option segments that did better than the critic expected
        workers.actor, workers.value, policy_coeff=1.0, value_coeff=0.01, functional=False
    )
    critic = RelabeledValueLoss(workers.value, gamma=WORKER_GAMMA)  # TD(0) on relabelled data
    optimizer = torch.optim.Adam(workers.parameters(), lr=LR, eps=ADAM_EPS, fused=True)
    buffer = make_sil_buffer(capacity=10_000, batch_size=512, alpha=0.6, beta=0.1)
    relabeler = OptionSegmentRelabeler(  # a segment that reached z'' also succeeded for z->z''
        registry,
        option_max_steps=OPTION_MAX_STEPS,
        gamma=WORKER_GAMMA,
        rewards=rewards,
        worker_keys=workers.actor.in_keys,
    )

    # ---- the env stack: stateless transforms only; everything that learns is above
    env = TransformedEnv(
        # 20% slipped moves, 300-step episodes, every grid in world `seed` (its one layout);
        # `seed` also seeds the stream of slips and starts (a second worker: another seed, the
        # same world)
        KeyDoorTreasureEnv(
            size=SIZE, batch_size=(NUM_ENVS,), slip=0.2, max_steps=300, world=seed, seed=seed
        ),
        Compose(
            compression,
            InitTracker(),  # is_init: the manager picks an option at an episode's start
            option_state_primer(batch_size=(NUM_ENVS,)),  # the option state the env carries
            OptionTermination(option_max_steps=OPTION_MAX_STEPS, gamma=MANAGER_GAMMA),
        ),
    )
    # one step of every grid per iteration, so that discovery runs after each step (as in the
    # recipe): an option seen at step t can be chosen at step t + 1
    collector = Collector(
        env,
        policy,
        frames_per_batch=NUM_ENVS,
        total_frames=-1,
        exploration_type=ExplorationType.RANDOM,
        track_traj_ids=False,
        auto_register_policy_transforms=False,  # the stack already has its InitTracker
    )

    def optimizer_step(loss: torch.Tensor) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], MAX_GRAD_NORM)
        optimizer.step()

    # ---- the loop: collect 4 steps, then one round of updates in the paper's order
    outcomes: list[dict] = []
    frames = 0  # env steps so far, all grids counted
    parts = iter(collector)
    while len(outcomes) < episodes:
        steps = []
        for _ in range(STEPS_PER_BATCH):
            part = next(parts).clone()  # the collector writes its next part in place
            discovery(part)  # 1. discover: the options these transitions reveal
            steps.append(part)
        batch = torch.cat(steps, dim=-1)  # [NUM_ENVS, STEPS_PER_BATCH]
        outcomes += finished_episodes(batch, frames, episodes - len(outcomes))
        frames += batch.numel()
        worker_reward(batch)  # 2. the worker reward ("next", "worker_reward") of each step
        manager.set_episodes(len(outcomes))  # epsilon decays per finished episode
        manager.update(**manager.completed_options(batch))  # 3. SMDP Q-learning
        with torch.no_grad():  # 4. A2C on the batch: GAE first, exploration options excluded
            a2c.value_estimator(batch)
        trained = registry.kind[batch.get(keys.OPTION)] != OptionKind.EXPLORATION
        if trained.any():
            out = a2c(batch[trained])
            optimizer_step(out["loss_objective"] + out["loss_critic"] + out["loss_entropy"])
        transitions = relabeler(batch)  # 5. option segments, relabelled, into the SIL buffer
        if transitions.batch_size.numel():
            buffer.extend(transitions)
        if len(buffer) == 0:
            continue
        for _ in range(SIL_UPDATES):  # 6. SIL, refreshing the samples' priorities
            sample = buffer.sample()
            out = sil(sample)
            optimizer_step(out["loss_sil_policy"] + out["loss_sil_value"])
            buffer.update_priority(sample.get("index"), out["priority"])
        for _ in range(CRITIC_UPDATES):  # 7. the critic on relabelled transitions
            optimizer_step(critic(buffer.sample())["loss_value"])
    collector.shutdown()
    return outcomes


def finished_episodes(batch, frames: int, wanted: int) -> list[dict]:
    """The first ``wanted`` episodes that ended in ``batch`` ``[B, T]``, in time order, after
    ``frames`` env steps before it."""
    nxt = batch.get("next")
    t, b = nxt.get(keys.DONE).squeeze(-1).T.nonzero(as_tuple=True)  # time-major
    t, b = t[:wanted], b[:wanted]
    solved = nxt.get(keys.TERMINATED).squeeze(-1)[b, t]  # terminated only at the goal
    task_reward = nxt.get(keys.STAGE)[b, t] + solved.long()  # the stage counts key and door
    steps = nxt.get(keys.ELAPSED_STEPS).reshape(batch.shape)[b, t]
    return [
        {"task_reward": int(r), "steps": int(s), "solved": bool(g), "env_steps": frames + f}
        for r, s, g, f in zip(task_reward, steps, solved, ((t + 1) * batch.shape[0]).tolist())
    ]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes to train")
    parser.add_argument("--seed", type=int, default=0, help="torch's seed and the layout's")
    args = parser.parse_args()
    results = main(episodes=args.episodes, seed=args.seed)
    last = results[-100:]
    print(
        f"{len(results)} episodes; last {len(last)}: "
        f"{sum(r['solved'] for r in last) / len(last):.0%} solved, "
        f"{sum(r['steps'] for r in last) / len(last):.1f} steps"
    )

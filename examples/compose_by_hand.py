"""The whole hierarchy composed by hand from the front door, top to bottom, in one file.

    python examples/compose_by_hand.py --episodes 1000 --seed 0
    python examples/compose_by_hand.py --episodes 1000 --seed 0 --workers 2  # MultiSyncCollector

What ``recipes/train.py`` builds from its config (``torchrl_hrl.experiment.build``) and runs with
its trainer and learner (``torchrl_hrl.learner.HRLUpdater``), spelled out as CleanRL's ``ppo.py``
spells out PPO: the env stack, the hierarchy (registry, manager, workers, policy), the three
worker losses, Adam and the SIL buffer, the relabeller, a stock torchrl ``Collector``, and the
update in plain sight. Every constructor is left at its defaults, which are the recipe's
(``torchrl_hrl/experiment/config.py``; sources in docs/FIDELITY.md;
``tests/test_constructor_defaults.py`` keeps the two equal); the comments say what they are.
With the same seed it gives the recipe's episodes, step for step (``recipes/train.py seed=S``:
all 1000 episodes of seeds 0, 1 and 2 were compared; the test compares the recipe's golden run).

With ``--workers W`` a stock torchrl ``MultiSyncCollector`` runs the same stack in W processes
(the 16 grids split among them), seeded the TorchRL way (``collector.set_seed(seed)`` gives the
workers ``seed, seed + 1, ...``: streams of slips and starts, the world stays ``seed``'s), with
the workers at their defaults (``WorkerConfig()``: every option's layers stored up front, as a
shared policy needs). Discovery then runs once per batch, and the weights are synced after each
round of updates.
"""

from __future__ import annotations

import argparse
from functools import partial

import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType

from torchrl_hrl import (
    ConnectedRegionCompression,
    HierarchicalPolicy,
    KeyDoorTreasureEnv,
    OptionDiscovery,
    OptionKind,
    OptionRegistry,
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
MAX_GRAD_NORM = 0.5  # gradient clipping of every update (not in the thesis)
SIL_UPDATES, CRITIC_UPDATES = 4, 1  # per round, from the SIL buffer


def make_env(
    compression: ConnectedRegionCompression, *, num_envs: int, world: int, seed: int | None = None
) -> TransformedEnv:
    """The env stack: stateless transforms only; everything that learns is in the policy."""
    return TransformedEnv(
        # 20% slipped moves, 300-step episodes, every grid in `world` (its one layout); `seed`
        # seeds only the stream of slips and starts (a collector's set_seed moves it too)
        KeyDoorTreasureEnv(
            size=SIZE, batch_size=(num_envs,), slip=0.2, max_steps=300, world=world, seed=seed
        ),
        Compose(
            compression,
            InitTracker(),  # is_init: the manager picks an option at an episode's start
            option_state_primer(batch_size=(num_envs,)),  # the option state the env carries
            OptionTermination(),  # options end after 6 steps; their return at gamma 0.9
        ),
    )


def main(episodes: int = 1000, seed: int = 0, workers: int = 1) -> list[dict]:
    """Train for ``episodes`` episodes; returns each finished episode's ``task_reward`` (key,
    door, goal: at most 3), ``steps``, ``optimal_steps``, ``solved`` and ``env_steps`` (frames
    so far). ``workers`` > 1: a ``MultiSyncCollector`` of that many processes."""
    torch.manual_seed(seed)  # the one seed: networks and choices here, the layout in the env
    torch.set_num_threads(1)  # tiny networks: a second thread only adds overhead

    # ---- the hierarchy: options, the manager choosing them, the workers executing them
    # the compression maps a cell to (region, local cell); "connected" cuts each block into
    # the parts the walls leave connected, so a region never spans both rooms
    compression = ConnectedRegionCompression(size=SIZE, region_size=REGION_SIZE)
    # options are discovered, never enumerated: by default room for the most this env's rules
    # can reveal (per region 1 exploration + 4 navigation options, 3 task events from 3 regions
    # each); 3 stages (need key, need door, door open) and 3 events (key, door, goal)
    registry = OptionRegistry(num_regions=compression.num_regions)
    # epsilon-greedy SMDP Q-learning over (stage, region): alpha 0.1, gamma 0.9, epsilon 0.995
    # decaying by 0.95 per finished episode (manager.set_episodes below) to 0.005; an
    # exploration option's outcome also credits the discovered option it stands for
    manager = TabularManager(registry)
    # one policy MLP and one value MLP per option ("separate", 64 wide), over the one-hot local
    # cell; the default storage, "auto", stores every option id's layers from the start, as a
    # policy shared with other processes needs; one process may store them as they appear
    # ("on_demand": the same numbers, faster on big grids)
    storage = "on_demand" if workers == 1 else "auto"
    option_workers = OptionWorkers(
        registry,
        WorkerConfig(option_storage=storage),
        num_cells=compression.cells_per_region,
        num_actions=4,  # north, east, south, west; key and door are taken on contact
    )
    # manager then worker, as one torchrl policy: the collector runs this very object, so a
    # Q-table update or a new option acts from the next step on
    policy = HierarchicalPolicy(manager, option_workers.actor)
    discovery = OptionDiscovery(registry)  # registers the options a batch reveals
    # the worker MDP's reward: +0.8 for the target region, -0.1 for another, +1 for the event
    worker_reward = WorkerReward(registry)

    # ---- the three worker losses, Adam, the SIL buffer and the relabeller that fills it
    # on-policy, GAE (lambda 0.95) cut at option ends; worker gamma 0.9 (not the thesis's 0.99),
    # entropy 0.001 (not 0.01, which keeps the sampled workers visibly random), critic 0.5
    a2c = make_worker_a2c_loss(option_workers.actor, option_workers.value)
    # imitate the option segments that did better than the critic expected (value weight 0.01)
    sil = SILLoss(option_workers.actor, option_workers.value)
    critic = RelabeledValueLoss(option_workers.value)  # TD(0), gamma 0.9, on relabelled data
    optimizer = option_workers.make_optimizer()  # Adam, lr 7e-4, eps 1e-8
    buffer = make_sil_buffer()  # 10,000 transitions, batches of 512, priorities alpha 0.6
    # a segment that reached z'' also succeeded for z -> z''; it stores what the workers read
    relabeler = OptionSegmentRelabeler(registry, worker_keys=option_workers.actor.in_keys)

    # ---- collection: one step of every grid per part, so that discovery runs after each step
    # in one process (as in the recipe): an option seen at step t can be chosen at step t + 1
    common = {"total_frames": -1, "exploration_type": ExplorationType.RANDOM}
    if workers == 1:
        env = make_env(compression, num_envs=NUM_ENVS, world=seed, seed=seed)
        collector = Collector(
            env,
            policy,
            frames_per_batch=NUM_ENVS,
            track_traj_ids=False,
            auto_register_policy_transforms=False,  # the stack already has its InitTracker
            **common,
        )
        parts_per_batch = STEPS_PER_BATCH
    else:  # every worker in world `seed`; TorchRL's seeding gives each its own stream
        factory = partial(make_env, compression, num_envs=NUM_ENVS // workers, world=seed)
        collector = MultiSyncCollector(
            [factory] * workers,
            policy,
            frames_per_batch=NUM_ENVS * STEPS_PER_BATCH,  # one part: a whole batch
            cat_results=0,  # [workers * grids, steps] rather than [workers, grids, steps]
            **common,
        )
        collector.set_seed(seed)
        parts_per_batch = 1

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
        for _ in range(parts_per_batch):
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
        buffer.extend(relabeler(batch))  # 5. option segments, relabelled, into the SIL buffer
        if len(buffer) == 0:
            if workers > 1:
                collector.update_policy_weights_()
            continue
        for _ in range(SIL_UPDATES):  # 6. SIL, refreshing the samples' priorities
            sample = buffer.sample()
            out = sil(sample)
            optimizer_step(out["loss_sil_policy"] + out["loss_sil_value"])
            buffer.update_priority(sample.get("index"), out["priority"])
        for _ in range(CRITIC_UPDATES):  # 7. the critic on relabelled transitions
            optimizer_step(critic(buffer.sample())["loss_value"])
        if workers > 1:  # 8. the workers' copy of the weights: registry, Q-table, networks
            collector.update_policy_weights_()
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
    optimal = nxt.get(keys.OPTIMAL_STEPS).reshape(batch.shape)[b, t]
    frames_at = ((t + 1) * batch.shape[0]).tolist()
    return [
        {
            "task_reward": int(r),
            "steps": int(s),
            "optimal_steps": int(o),
            "solved": bool(g),
            "env_steps": frames + f,
        }
        for r, s, o, g, f in zip(task_reward, steps, optimal, solved, frames_at)
    ]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes to train")
    parser.add_argument("--seed", type=int, default=0, help="torch's seed and the layout's")
    parser.add_argument("--workers", type=int, default=1, help="> 1: a MultiSyncCollector")
    args = parser.parse_args()
    results = main(episodes=args.episodes, seed=args.seed, workers=args.workers)
    last = results[-100:]
    print(
        f"{len(results)} episodes; last {len(last)}: "
        f"{sum(r['solved'] for r in last) / len(last):.0%} solved, "
        f"{sum(r['steps'] for r in last) / len(last):.1f} steps, steps ratio "
        f"{sum(r['steps'] / max(r['optimal_steps'], 1) for r in last) / len(last):.3f}"
    )

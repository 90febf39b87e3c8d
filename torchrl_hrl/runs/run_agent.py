"""One run's agent taken out of a batched learner, in the layout of that run alone."""

from __future__ import annotations

import torch
from torch import Tensor

from torchrl_hrl.learner import Agent
from torchrl_hrl.options.registry import NAVIGATION, UNUSED
from torchrl_hrl.options.workers import OptionNetwork
from torchrl_hrl.runs.layout import RunLayout


@torch.no_grad()
def copy_run_agent(group: Agent, layout: RunLayout, run: int, alone: Agent) -> None:
    """Writes run ``run``'s options, manager table and worker layers of the batched ``group``
    agent into ``alone``, a fresh agent of that run alone (``make_agent`` of its config).

    In the group, run ``r`` owns regions ``r * R .. r * R + R - 1`` (:class:`RunLayout`), its
    exploration options are those regions' ids, and its discovered options hold ids among every
    run's, in order of discovery. Alone, the same options get the ids the run alone hands out:
    the ``R`` exploration options first, then the discovered ones in the same order; every table
    indexed by region or option id is read at the run's rows and columns and renumbered so, and
    each per-option (or per-region) worker layer is the group's layer of that option. What is
    not learnt (the layers' initial draws, the compression) stays ``alone``'s own. Raises
    ``ValueError`` when ``alone`` has not the run's regions or room for its options.
    """
    registry, regions = group.registry, layout.regions_per_run
    first_region = run * regions
    registered = torch.arange(registry.num_options, device=registry.kind.device)
    old = registered[layout.run_of_region(registry.start_region[registered]) == run]
    count = old.numel()
    alone_registry = alone.registry
    if alone_registry.num_regions != regions or count > alone_registry.capacity:
        raise ValueError(
            f"run {run} has {regions} regions and {count} options; the agent given has "
            f"{alone_registry.num_regions} regions and room for {alone_registry.capacity} options"
        )
    new_id = torch.full((registry.capacity,), UNUSED, dtype=torch.long, device=old.device)
    new_id[old] = torch.arange(count, device=old.device)
    run_regions = slice(first_region, first_region + regions)

    def renumbered(ids: Tensor) -> Tensor:  # group ids (or -1) as the run alone's
        return torch.where(ids >= 0, new_id[ids.clamp_min(0)], ids)

    kind, targets = registry.kind[old], registry.target[old]
    state = {name: value.clone() for name, value in alone_registry.state_dict().items()}
    for name, values in (
        ("kind", kind),
        ("start_region", registry.start_region[old] - first_region),
        ("target", torch.where(kind == NAVIGATION, targets - first_region, targets)),
        ("task_stage", registry.task_stage[old]),
        ("active", registry.active[old]),
    ):
        state[name][:count] = values
        state[name][count:] = False if name == "active" else UNUSED
    state["navigation_ids"] = renumbered(registry.navigation_ids[run_regions, run_regions])
    state["task_ids"] = renumbered(registry.task_ids[run_regions])
    state["available"].zero_()
    state["available"][..., :count] = registry.available[:, run_regions][..., old]
    state["count"].fill_(count)
    # its workers hold the run's layers (the registry's listener)
    alone_registry.load_state_dict(state)

    manager, alone_manager = group.manager, alone.manager
    for name in ("q_table", "decision_counts"):
        table = getattr(alone_manager, name)
        table.zero_()
        table[..., :count] = getattr(manager, name)[:, run_regions][..., old]
    for name in ("episodes", "env_steps"):  # per run in a group, scalar alone
        getattr(alone_manager, name).copy_(getattr(manager, name)[run])

    discovered = old[regions:]  # the run's options after its exploration ones
    for network, alone_network in (
        (group.workers.policy_network, alone.workers.policy_network),
        (group.workers.value_network, alone.workers.value_network),
    ):
        layers = discovered - network.first_option  # their rows in the group's stacks
        trunk_rows = layers if network._trunk_index_source == "separate" else run_regions
        _copy_rows(network, alone_network, trunk_rows, layers)


def _copy_rows(
    network: OptionNetwork, alone: OptionNetwork, trunk_rows: Tensor | slice, head_rows: Tensor
) -> None:
    """Each of ``alone``'s stacked layers from the group ``network``'s rows (the trunk's, then
    the heads'), into its first rows."""
    for stack, alone_stack, rows in (
        (network.trunk, alone.trunk, trunk_rows),
        (network.head, alone.head, head_rows),
    ):
        for layer, alone_layer in zip(stack.layers, alone_stack.layers, strict=True):
            for name in ("weight", "bias"):
                values = getattr(layer, name)[rows]
                getattr(alone_layer, name)[: values.shape[0]] = values

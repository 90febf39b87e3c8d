"""Checksummed, atomically written checkpoint files, loaded without running pickled code.

A checkpoint file is a short ASCII header followed by the payload::

    torchrl-hrl checkpoint\\n
    format 2\\n
    sha256 <64 lowercase hex digits of the payload's SHA-256>\\n
    size <the payload's length in bytes, decimal>\\n
    <payload: the bytes torch.save writes (a zip archive)>

:func:`load_checkpoint` checks the header, the payload's length and its digest before it
unpickles anything, then reads the payload with ``torch.load(..., weights_only=True)``, which
only rebuilds tensors and plain data (dicts, lists, tuples, sets, numbers, strings, ``None``,
``torch.Size`` / dtypes / devices) and refuses anything that would run code.

Tensordicts (the collector's carrier, the relabeller's held-over steps), which ``weights_only``
refuses, are stored as tagged plain dicts and rebuilt on load, so callers get back the objects
they saved. Any other type is refused when saving (``TypeError`` naming where it is in the
state), never discovered at resume time.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import tempfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch
import torchrl.checkpoint
from tensordict import LazyStackedTensorDict, NonTensorData, TensorDict, TensorDictBase

__all__ = [
    "CHECKPOINT_NAME",
    "FORMAT_VERSION",
    "RUN_OF_A_GROUP",
    "CheckpointError",
    "load_checkpoint",
    "remove_stale_temp_files",
    "save_checkpoint",
]

CHECKPOINT_NAME = "checkpoint.pt"
#: The entry of a batched seed group's run checkpoint (its agent alone, no trainer state: the
#: group resumes as a group), torchrl_hrl/experiment/batched_group.py.
RUN_OF_A_GROUP = "batched_group_run"
#: 1: a bare ``torch.save`` file (pickled objects). 2: header + SHA-256 + weights-only payload.
FORMAT_VERSION = 2
MAGIC = b"torchrl-hrl checkpoint\n"
#: The key that marks an encoded value in the payload (a dict holding it is not a plain dict).
TAG = "__torchrl_hrl__"
#: What ``tempfile.mkstemp`` puts between the prefix and the suffix of a temporary name.
_TEMP_INFIX = re.compile(r"[A-Za-z0-9_]+")
_HEADER_LINES = 3  # after the magic line: format, sha256, size
_PLAIN_LEAVES = (
    bool,
    int,
    float,
    complex,
    str,
    bytes,
    bytearray,
    type(None),
    torch.Size,
    torch.dtype,
    torch.device,
)


class CheckpointError(torchrl.checkpoint.CheckpointError):
    """A checkpoint is missing, unreadable, or does not match the run that loads it. A kind of
    ``torchrl.checkpoint.CheckpointError``, so one ``except`` catches either's."""


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Write ``state`` to ``path`` atomically, with a checksum of its contents.

    The bytes go to a temporary file ``.<name>.<random>.tmp`` in the same directory, are flushed
    to disk, and the file is renamed over ``path`` in one step: a crash at any point leaves
    either the previous checkpoint or the new one, never a truncated file (a killed process
    may leave the temporary file: :func:`remove_stale_temp_files`).

    Raises:
        TypeError: ``state`` holds a value a checkpoint cannot store (nothing is written).
    """
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(_encode({"format_version": FORMAT_VERSION, **state}, "state"), buffer)
    payload = buffer.getvalue()
    header = MAGIC + (
        f"format {FORMAT_VERSION}\n"
        f"sha256 {hashlib.sha256(payload).hexdigest()}\n"
        f"size {len(payload)}\n"
    ).encode("ascii")
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as tmp:
            tmp.write(header)
            tmp.write(payload)
            tmp.flush()
            os.fsync(tmp.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path, *, expected: dict[str, Any] | None = None) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Args:
        path: the checkpoint file.
        expected: entries of the saved ``"identity"`` dict that must be equal (e.g. grid size,
            architecture, option capacity); the first difference is reported.

    Raises:
        CheckpointError: with one line naming the file and what is wrong with it (missing,
            truncated, not a checkpoint, another format, damaged, refused by the weights-only
            loader, or saved by a run that does not match ``expected``).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint file")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise CheckpointError(f"{path}: unreadable checkpoint ({error.strerror})") from None
    payload = _verified_payload(path, data)
    try:
        state = _decode(torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True))
    except Exception as error:  # a digest-checked payload torch cannot (or must not) read
        raise CheckpointError(f"{path}: unreadable checkpoint ({_load_failure(error)})") from None
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: not a torchrl-hrl checkpoint of format {FORMAT_VERSION}")
    saved = state.get("identity", {})
    for key, value in (expected or {}).items():
        if saved.get(key) != value:
            raise CheckpointError(
                f"{path}: checkpoint has {key}={saved.get(key)!r} but this run has {key}={value!r}"
            )
    return state


def remove_stale_temp_files(run_dir: str | Path, name: str = CHECKPOINT_NAME) -> list[Path]:
    """Delete the temporary files ``.<name>.<random>.tmp`` that :func:`save_checkpoint` leaves
    in ``run_dir`` when its process is killed mid-save; returns the removed paths (sorted).

    Call it when a run starts, before anything saves to ``run_dir``: a save in progress in
    another process would lose its temporary file.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    prefix, suffix = f".{name}.", ".tmp"
    removed = []
    for entry in sorted(run_dir.iterdir()):
        entry_name = entry.name
        if not (
            entry_name.startswith(prefix)
            and entry_name.endswith(suffix)
            and _TEMP_INFIX.fullmatch(entry_name[len(prefix) : -len(suffix)])
        ):
            continue
        if entry.is_file() or entry.is_symlink():
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


# ------------------------------------------------------------------------------------ reading
def _verified_payload(path: Path, data: bytes) -> memoryview:
    """The payload of a checkpoint file's bytes, once its header, length and digest check out."""
    if not data.startswith(MAGIC):
        if data[:4] == b"PK\x03\x04" or data[:1] == b"\x80":  # a torch zip / legacy pickle
            raise CheckpointError(
                f"{path}: not a torchrl-hrl checkpoint of format {FORMAT_VERSION} "
                "(a torch file without a checkpoint header, e.g. one of format 1)"
            )
        if not data:
            reason = "empty file"
        elif MAGIC.startswith(data):
            reason = "truncated in its header"
        else:
            reason = "no torchrl-hrl header"
        raise CheckpointError(f"{path}: unreadable checkpoint ({reason})")
    view = memoryview(data)
    start = len(MAGIC)
    fields = []
    for _ in range(_HEADER_LINES):
        end = data.find(b"\n", start, start + 100)
        if end < 0:
            if len(data) < start + 100:
                raise CheckpointError(f"{path}: unreadable checkpoint (truncated in its header)")
            raise CheckpointError(f"{path}: unreadable checkpoint (damaged header)")
        fields.append(bytes(view[start:end]).split(b" "))
        start = end + 1
    (format_field, digest_field, size_field) = fields
    if len(format_field) != 2 or format_field[0] != b"format":
        raise CheckpointError(f"{path}: unreadable checkpoint (damaged header)")
    if format_field[1] != str(FORMAT_VERSION).encode():
        found = format_field[1].decode("ascii", "replace")
        raise CheckpointError(
            f"{path}: not a torchrl-hrl checkpoint of format {FORMAT_VERSION} (it has format "
            f"{found!r})"
        )
    if (
        len(digest_field) != 2
        or digest_field[0] != b"sha256"
        or not re.fullmatch(rb"[0-9a-f]{64}", digest_field[1])
        or len(size_field) != 2
        or size_field[0] != b"size"
        or not size_field[1].isdigit()
    ):
        raise CheckpointError(f"{path}: unreadable checkpoint (damaged header)")
    size = int(size_field[1])
    payload = view[start:]
    if len(payload) < size:
        raise CheckpointError(
            f"{path}: unreadable checkpoint (truncated: {len(payload)} of {size} payload bytes)"
        )
    if len(payload) > size:
        raise CheckpointError(
            f"{path}: unreadable checkpoint ({len(payload) - size} bytes past the payload)"
        )
    if hashlib.sha256(payload).hexdigest().encode("ascii") != digest_field[1]:
        raise CheckpointError(f"{path}: checksum mismatch (file damaged)")
    return payload


def _load_failure(error: Exception) -> str:
    """One line saying why ``torch.load(weights_only=True)`` (or decoding) failed."""
    text = str(error)
    refused = re.search(r"unsupported global:? (?:GLOBAL )?([\w.]+)", text, re.IGNORECASE)
    if refused:
        return f"refused to load {refused.group(1)}: only tensors and plain data are loaded"
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


# ----------------------------------------------------------------------- encoding the state
def _encode(value: Any, where: str) -> Any:
    """``value`` with everything ``torch.load(weights_only=True)`` refuses made plain."""
    kind = type(value)
    if kind is torch.Tensor or kind is torch.nn.Parameter or kind in _PLAIN_LEAVES:
        return value
    if isinstance(value, torch.Tensor):  # e.g. a MemoryMappedTensor: store its values
        return value.as_subclass(torch.Tensor)
    if kind is dict or kind is OrderedDict:
        for key in value:
            if type(key) not in _PLAIN_LEAVES and type(key) is not tuple:
                raise TypeError(
                    f"a checkpoint cannot store {where} (a key of type {type(key).__qualname__})"
                )
        entries = kind((key, _encode(item, f"{where}/{key}")) for key, item in value.items())
        _copy_attributes(value, entries, lambda item: _encode(item, f"{where}.<attribute>"))
        if TAG in entries:  # a plain dict that happens to hold the tag key
            return {TAG: "dict", "ordered": kind is OrderedDict, "entries": entries}
        return entries
    if kind is list or kind is tuple or kind is set:
        return kind(_encode(item, f"{where}[{i}]") for i, item in enumerate(value))
    if isinstance(value, TensorDictBase):
        return _encode_tensordict(value, where)
    if isinstance(value, NonTensorData):
        return {
            TAG: "non_tensor",
            "data": _encode(value.data, f"{where}.data"),
            "batch_size": list(value.batch_size),
        }
    raise TypeError(
        f"a checkpoint cannot store {where} (a {kind.__module__}.{kind.__qualname__}): only "
        "tensors, tensordicts and plain data"
    )


def _encode_tensordict(td: TensorDictBase, where: str) -> dict:
    common = {
        "batch_size": list(td.batch_size),
        "device": None if td.device is None else str(td.device),
    }
    if isinstance(td, LazyStackedTensorDict) or not isinstance(td, TensorDict):
        td = td.to_tensordict()  # a lazy stack or another tensordict type: stored dense
    return {
        TAG: "tensordict",
        "entries": {key: _encode(item, f"{where}/{key}") for key, item in td.items()},
        "names": list(td.names) if td._has_names() else None,
        **common,
    }


def _decode(value: Any) -> Any:
    """The objects :func:`_encode` made plain, rebuilt."""
    kind = type(value)
    if kind is dict or kind is OrderedDict:
        tag = value.get(TAG)
        if tag is None:
            return _copy_attributes(
                value, kind((key, _decode(item)) for key, item in value.items()), _decode
            )
        if tag not in _DECODERS:
            raise ValueError(f"unknown encoded value {tag!r}")
        return _DECODERS[tag](value)
    if kind is list or kind is tuple or kind is set:
        return kind(_decode(item) for item in value)
    return value


def _copy_attributes(source: dict, target: dict, convert) -> dict:
    """``target`` with the attributes of ``source`` (an OrderedDict's, e.g. the ``_metadata`` of
    a module's or a tensordict's ``state_dict``, which ``load_state_dict`` reads), converted."""
    for name, attribute in getattr(source, "__dict__", {}).items():
        setattr(target, name, convert(attribute))
    return target


def _decode_dict(value: dict) -> dict:
    kind = OrderedDict if value["ordered"] else dict
    entries = value["entries"]
    return _copy_attributes(
        entries, kind((key, _decode(item)) for key, item in entries.items()), _decode
    )


def _device(value: dict) -> str | None:
    # every tensor is loaded on the cpu (map_location), so the tensordict is too
    return None if value["device"] is None else "cpu"


def _decode_tensordict(value: dict) -> TensorDict:
    return TensorDict(
        {key: _decode(item) for key, item in value["entries"].items()},
        batch_size=value["batch_size"],
        device=_device(value),
        names=value["names"],
    )


_DECODERS = {
    "dict": _decode_dict,
    "tensordict": _decode_tensordict,
    "non_tensor": lambda value: NonTensorData(
        data=_decode(value["data"]), batch_size=value["batch_size"]
    ),
}

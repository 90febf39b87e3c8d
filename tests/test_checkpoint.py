"""Checkpoint files and the csv log they are resumed with."""

from __future__ import annotations

import hashlib
import io
import os
import re
import stat
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path

import pytest
import torch
from tensordict import NonTensorData, TensorDict, TensorDictBase

from torchrl_hrl.experiment import CheckpointError, LoggerConfig, load_checkpoint, save_checkpoint
from torchrl_hrl.experiment import checkpoint as checkpoint_module
from torchrl_hrl.experiment.checkpoint import FORMAT_VERSION, remove_stale_temp_files
from torchrl_hrl.experiment.scalar_logger import ScalarLogger


def with_header(payload: bytes, *, version: int = FORMAT_VERSION) -> bytes:
    """``payload`` behind the documented checkpoint header, with its true digest and size."""
    digest = hashlib.sha256(payload).hexdigest()
    header = f"torchrl-hrl checkpoint\nformat {version}\nsha256 {digest}\nsize {len(payload)}\n"
    return header.encode("ascii") + payload


def torch_bytes(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def one_line_error(path: Path, **kwargs) -> str:
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path, **kwargs)
    message = str(error.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    return message


def test_checkpoint_round_trip_and_identity_mismatch(tmp_path: Path):
    path = save_checkpoint({"identity": {"size": 8}, "value": torch.arange(3)}, tmp_path / "c.pt")
    state = load_checkpoint(path, expected={"size": 8})
    assert torch.equal(state["value"], torch.arange(3))
    with pytest.raises(
        CheckpointError, match=r"c\.pt: checkpoint has size=8 but this run has size=16"
    ):
        load_checkpoint(path, expected={"size": 16})


def test_corrupt_or_missing_checkpoint_gives_one_line_error(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    with pytest.raises(CheckpointError, match="no checkpoint file"):
        load_checkpoint(path)
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    assert "unreadable checkpoint" in str(error.value) and "\n" not in str(error.value)
    torch.save({"something": 1}, path)
    with pytest.raises(CheckpointError, match="not a torchrl-hrl checkpoint"):
        load_checkpoint(path)


def test_crash_while_saving_keeps_the_previous_checkpoint(tmp_path: Path, monkeypatch):
    path = save_checkpoint({"identity": {}, "generation": 1}, tmp_path / "checkpoint.pt")

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed mid-save")

    monkeypatch.setattr(checkpoint_module.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"identity": {}, "generation": 2}, path)
    assert load_checkpoint(path)["generation"] == 1
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_csv_logger_truncates_rows_after_a_checkpoint(tmp_path: Path):
    logger = ScalarLogger(LoggerConfig(backend="csv"), tmp_path)
    for step in (10, 20, 30):
        logger.log({"loss": step / 10}, step=step)
    logger.close()
    ScalarLogger(LoggerConfig(backend="csv"), tmp_path).truncate(step=20)
    assert (tmp_path / "logs" / "scalars" / "loss.csv").read_text().split() == ["10,1.0", "20,2.0"]


def test_the_file_is_a_header_then_a_weights_only_payload(tmp_path: Path):
    path = save_checkpoint({"identity": {}, "value": torch.arange(3)}, tmp_path / "c.pt")
    data = path.read_bytes()
    lines = data.split(b"\n", 4)
    assert lines[:2] == [b"torchrl-hrl checkpoint", f"format {FORMAT_VERSION}".encode()]
    payload = lines[4]
    assert lines[2] == b"sha256 " + hashlib.sha256(payload).hexdigest().encode()
    assert lines[3] == f"size {len(payload)}".encode()
    state = torch.load(io.BytesIO(payload), weights_only=True)
    assert torch.equal(state["value"], torch.arange(3))


def test_zeroed_bytes_inside_the_payload_are_a_checksum_mismatch(tmp_path: Path):
    weights = torch.randn(40_000)  # 160 KB
    path = save_checkpoint({"identity": {}, "weights": weights}, tmp_path / "checkpoint.pt")
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 53_000] = bytes(53_000)
    path.write_bytes(bytes(data))
    assert one_line_error(path) == f"{path}: checksum mismatch (file damaged)"


class WritesAMarker:
    """Unpickling it creates ``marker``: what a checkpoint must never do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_a_payload_that_would_run_code_is_refused_without_running_it(tmp_path: Path):
    marker = tmp_path / "code-ran"
    payload = torch_bytes(
        {"format_version": FORMAT_VERSION, "identity": {}, "x": WritesAMarker(marker)}
    )
    torch.load(io.BytesIO(payload), weights_only=False)  # the craft works: unpickling runs it
    assert marker.exists()
    marker.unlink()

    path = tmp_path / "checkpoint.pt"
    path.write_bytes(with_header(payload))  # a valid header and digest: only the loader refuses
    message = one_line_error(path)
    assert "unreadable checkpoint (refused to load" in message and "open" in message
    assert not marker.exists()

    path.write_bytes(payload)  # the same pickle as a bare torch file (as format 1 wrote them)
    assert "not a torchrl-hrl checkpoint" in one_line_error(path)
    assert not marker.exists()


def test_no_environment_variable_makes_a_checkpoint_run_code(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    marker = tmp_path / "code-ran"
    payload = torch_bytes(
        {"format_version": FORMAT_VERSION, "identity": {}, "x": WritesAMarker(marker)}
    )
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(with_header(payload))
    assert "unreadable checkpoint (refused to load" in one_line_error(path)
    assert not marker.exists()


def assert_same(loaded, saved, where="state"):
    assert type(loaded) is type(saved), where
    if isinstance(saved, TensorDictBase):
        assert loaded.batch_size == saved.batch_size and loaded.names == saved.names, where
        assert sorted(loaded.keys()) == sorted(saved.keys()), where
        for key in saved.keys():
            assert_same(loaded._get_str(key, None), saved._get_str(key, None), f"{where}/{key}")
    elif isinstance(saved, NonTensorData):
        assert loaded.data == saved.data and loaded.batch_size == saved.batch_size, where
    elif isinstance(saved, torch.Tensor):
        assert loaded.dtype == saved.dtype and torch.equal(loaded, saved), where
    elif isinstance(saved, dict):
        assert list(loaded) == list(saved), where
        attributes = getattr(saved, "__dict__", {})  # e.g. the _metadata of a state_dict
        if attributes:
            assert_same(getattr(loaded, "__dict__", {}), attributes, f"{where}.<attributes>")
        for key in saved:
            assert_same(loaded[key], saved[key], f"{where}/{key}")
    elif isinstance(saved, (list, tuple)):
        assert len(loaded) == len(saved), where
        for i, (a, b) in enumerate(zip(loaded, saved, strict=True)):
            assert_same(a, b, f"{where}[{i}]")
    else:
        assert loaded == saved, where


def test_round_trip_of_tensordicts_rng_and_optimizer_state(tmp_path: Path):
    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(4, 3)).sum().backward()
    optimizer.step()
    carrier = TensorDict(
        {
            "position": torch.arange(8).reshape(4, 2),
            "done": torch.zeros(4, 1, dtype=torch.bool),
            "next": {"reward": torch.randn(4, 1), "inner": {"x": torch.ones(4, 3, 2)}},
            "label": "grid",
        },
        batch_size=[4],
    )
    state = {
        "identity": {"size": 8, "architecture": "separate", "capacity": None},
        "carrier": carrier,
        "named": TensorDict({"x": torch.zeros(2, 3)}, batch_size=[2, 3], names=["env", "time"]),
        "relabeler": {"carry": carrier["next"].clone(), "carry_valid": torch.ones(4, dtype=bool)},
        "torch_rng": torch.get_rng_state(),
        "optimizer": optimizer.state_dict(),
        "model": model.state_dict(),
        "plain": {
            0: [1, 2.5, "three", None, True],
            "shape": torch.Size([2, 3]),
            "pair": (1, "a"),
            "dtype": torch.float16,
            "inf": float("inf"),
        },
        "tagged": {checkpoint_module.TAG: "not an encoded value", "x": torch.ones(1)},
        "td_state": carrier.state_dict(),  # an OrderedDict whose _metadata load_state_dict reads
    }
    tagged = OrderedDict(state["model"])
    tagged[checkpoint_module.TAG] = "x"
    tagged._metadata = state["model"]._metadata
    state["tagged_ordered"] = tagged
    path = save_checkpoint(state, tmp_path / "checkpoint.pt")
    assert path.read_bytes().startswith(b"torchrl-hrl checkpoint\n")
    loaded = load_checkpoint(path, expected={"size": 8, "capacity": None})
    assert loaded.pop("format_version") == FORMAT_VERSION
    assert_same(loaded, state)
    assert loaded["carrier"]["label"] == "grid"
    restored = torch.optim.Adam(torch.nn.Linear(3, 2).parameters(), lr=1e-3)
    restored.load_state_dict(loaded["optimizer"])
    torch.set_rng_state(loaded["torch_rng"])
    assert loaded["tagged_ordered"]._metadata == state["model"]._metadata
    rebuilt = carrier.clone()
    rebuilt["position"].zero_()
    rebuilt.load_state_dict(loaded["td_state"])
    assert_same(rebuilt, carrier)


class NotPlain:
    pass


def test_a_value_a_checkpoint_cannot_hold_is_refused_when_saving(tmp_path: Path):
    path = save_checkpoint({"identity": {}, "generation": 1}, tmp_path / "checkpoint.pt")
    with pytest.raises(TypeError, match=r"state/learner/extra\[1\] \(a .*NotPlain\)"):
        save_checkpoint({"identity": {}, "learner": {"extra": [1, NotPlain()]}}, path)
    assert load_checkpoint(path)["generation"] == 1
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (lambda data: data[: len(data) - 100], r"unreadable checkpoint \(truncated: \d+ of \d+"),
        (lambda data: data[:30], r"unreadable checkpoint \(truncated in its header\)"),
        (lambda data: data[:10], r"unreadable checkpoint \(truncated in its header\)"),
        (lambda data: b"", r"unreadable checkpoint \(empty file\)"),
        (lambda data: data + b"\0" * 8, r"unreadable checkpoint \(8 bytes past the payload\)"),
        (lambda data: b"\0" * len(data), r"unreadable checkpoint \(no torchrl-hrl header\)"),
        (
            lambda data: data.replace(b"format 2\n", b"format 3\n", 1),
            r"not a torchrl-hrl checkpoint of format 2 \(it has format '3'\)",
        ),
        (
            lambda data: data.replace(b"sha256 ", b"sha1 ", 1),
            r"unreadable checkpoint \(damaged header\)",
        ),
    ],
)
def test_a_damaged_file_gives_one_line_naming_it(tmp_path: Path, damage, expected: str):
    path = save_checkpoint({"identity": {}, "w": torch.randn(1000)}, tmp_path / "checkpoint.pt")
    path.write_bytes(damage(path.read_bytes()))
    assert re.search(expected, one_line_error(path))


def test_a_format_1_checkpoint_is_named_as_such(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(torch_bytes({"format_version": 1, "identity": {}}))
    assert "not a torchrl-hrl checkpoint of format 2" in one_line_error(path)


KILLED_MID_SAVE = """
import os, signal, sys
import torch
from torchrl_hrl.experiment import checkpoint
checkpoint.os.replace = lambda *args: os.kill(os.getpid(), signal.SIGKILL)
checkpoint.save_checkpoint({"identity": {}, "w": torch.ones(3)}, sys.argv[1])
"""


def test_stale_temp_files_of_a_killed_save_are_removed(tmp_path: Path):
    path = save_checkpoint({"identity": {}, "generation": 1}, tmp_path / "checkpoint.pt")
    killed = subprocess.run([sys.executable, "-c", KILLED_MID_SAVE, str(path)], check=False)
    assert killed.returncode == -9
    stale = [p for p in tmp_path.iterdir() if p != path]
    assert len(stale) == 1 and re.fullmatch(r"\.checkpoint\.pt\.\w+\.tmp", stale[0].name)
    (tmp_path / ".checkpoint.pt.abc_123.tmp").write_bytes(b"half")
    unrelated = [".checkpoint.pt.tmp", "checkpoint.pt.abc.tmp", ".other.pt.abc.tmp", "x.tmp"]
    for name in unrelated:
        (tmp_path / name).write_bytes(b"keep")
    removed = remove_stale_temp_files(tmp_path)
    assert removed == sorted([*stale, tmp_path / ".checkpoint.pt.abc_123.tmp"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["checkpoint.pt", *unrelated])
    assert load_checkpoint(path)["generation"] == 1
    assert remove_stale_temp_files(tmp_path) == []
    assert remove_stale_temp_files(tmp_path / "missing") == []
    (tmp_path / ".other.pt.abc.tmp").unlink()
    assert remove_stale_temp_files(tmp_path, "other.pt") == []


def test_truncate_keeps_only_well_formed_rows_up_to_the_step(tmp_path: Path):
    scalars = tmp_path / "logs" / "scalars"
    scalars.mkdir(parents=True)
    loss = scalars / "loss.csv"
    loss.write_bytes(
        b"4,nan\n"
        b"8,-1e-05\n"
        b"10,1.0\n"
        b"\0\0\0\0\0\0\n"  # a NUL-filled block a crash left
        b"12,\n"
        b"1x,2.0\n"
        b"14,2.0,3.0\n"
        b"\0\015,1.5\n"
        b"16,inf\n"
        b"\xff\xfe,1\n"
        b"20,2.0\n"
        b"30,3.0\n"  # logged after the checkpoint at step 20
        b"40,4."  # a half-written last line
    )
    os.chmod(loss, 0o644)
    (scalars / "epsilon.csv").write_bytes(b"\0" * 64)
    (scalars / "clean.csv").write_bytes(b"10,0.5\n20,0.25\n")
    (scalars / "huge.csv").write_bytes(b"1" * 5000 + b",1.0\n10,1.0\n")
    (scalars / ".loss.csv.abc123.tmp").write_bytes(b"left by a killed truncate")
    logger = ScalarLogger(LoggerConfig(backend="csv"), tmp_path)
    logger.truncate(step=20)
    assert loss.read_bytes() == b"4,nan\n8,-1e-05\n10,1.0\n16,inf\n20,2.0\n"
    assert stat.S_IMODE(loss.stat().st_mode) == 0o644
    assert (scalars / "epsilon.csv").read_bytes() == b""
    assert (scalars / "clean.csv").read_bytes() == b"10,0.5\n20,0.25\n"
    assert (scalars / "huge.csv").read_bytes() == b"10,1.0\n"
    assert sorted(p.name for p in scalars.iterdir()) == [
        "clean.csv",
        "epsilon.csv",
        "huge.csv",
        "loss.csv",
    ]
    logger.log({"loss": 2.5}, step=25)
    logger.truncate(step=22)  # the logger's open file is reopened after the rewrite
    logger.log({"loss": 3.0}, step=30)
    logger.close()
    assert loss.read_bytes().endswith(b"20,2.0\n30,3.0\n")

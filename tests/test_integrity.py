"""Nothing lost: model files verified by the hash recorded when they were written, byte-stable
training states, and no temporary file of a killed write left inside an output.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from cdpc import io, losses
from cdpc.decoder_training import checkpoint_path, train_decoder
from cdpc.io import (DIGEST_SUFFIX, TEMP_PREFIX, CorruptFileError, atomic_path, digest_path, load_torch,
                     remove_temp_files, verify_file, write_bytes_verified, write_torch)
from cdpc.models import EnsembleDynamics
from cdpc.resume import STATE_FILE
from conftest import ROOT, make_project_copy
from test_decoder_training import settings, toy  # noqa: F401  (toy: the fixture of a tiny decoder problem)


def _model() -> EnsembleDynamics:
    torch.manual_seed(0)
    return EnsembleDynamics(5, 3, members=2, hidden=8, layers=2)


def _flip_a_weight_byte(path: Path, model: torch.nn.Module) -> None:
    """Flip one byte inside the stored bytes of a weight tensor (not in the zip's headers)."""
    data = bytearray(path.read_bytes())
    weights = next(p for name, p in model.named_parameters() if "weight" in name).detach().numpy().tobytes()
    at = data.find(weights)
    assert at >= 0 and data.find(weights, at + 1) < 0, "the weight bytes should occur once in the file"
    data[at + len(weights) // 2] ^= 0x01
    path.write_bytes(bytes(data))


# --------------------------------------------------------------------------- verified torch files


def test_a_flipped_weight_byte_raises_one_line_naming_the_file(tmp_path):
    model = _model()
    path = tmp_path / "dynamics.pt"
    model.save(path)
    _flip_a_weight_byte(path, model)
    torch.load(path, weights_only=True)  # what went unnoticed: torch reads it without complaint
    for load in (lambda: EnsembleDynamics.load(path), lambda: load_torch(path, weights_only=True)):
        with pytest.raises(CorruptFileError) as caught:
            load()
        message = str(caught.value)
        assert "\n" not in message
        assert message.startswith(f"corrupt file {path}: its SHA-256 differs from the one recorded when it was written")
        assert caught.value.path == path and isinstance(caught.value, RuntimeError)


def test_a_file_without_its_recorded_hash_raises(tmp_path):
    path = tmp_path / "dynamics.pt"
    _model().save(path)
    digest_path(path).unlink()
    with pytest.raises(CorruptFileError, match=rf"^unverified file {path}: no SHA-256 was recorded .*dynamics.pt.sha256"):
        EnsembleDynamics.load(path)
    torch.save({"w": torch.ones(2)}, tmp_path / "plain.pt")  # torch.save alone records nothing
    with pytest.raises(CorruptFileError, match="no SHA-256 was recorded"):
        load_torch(tmp_path / "plain.pt", weights_only=True)
    digest_path(path).write_text("not a digest\n")
    with pytest.raises(CorruptFileError, match="is not a SHA-256 hex digest"):
        load_torch(path, weights_only=True)
    with pytest.raises(CorruptFileError, match=rf"^missing file {tmp_path / 'gone.pt'}: the file does not exist"):
        load_torch(tmp_path / "gone.pt")


def test_an_untouched_file_loads(tmp_path):
    model = _model().eval()
    path = tmp_path / "dynamics.pt"
    model.save(path)
    loaded = EnsembleDynamics.load(path)
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    digest = write_torch(tmp_path / "obj.pt", {"log": [{"a": 1.5}], "t": torch.arange(3)})
    assert load_torch(tmp_path / "obj.pt", weights_only=True)["log"] == [{"a": 1.5}]
    assert verify_file(tmp_path / "obj.pt") == digest


def test_the_same_object_writes_the_same_bytes_and_digest(tmp_path):
    model = _model()
    model.save(tmp_path / "a.pt")
    model.save(tmp_path / "b.pt")
    a, b = (tmp_path / "a.pt").read_bytes(), (tmp_path / "b.pt").read_bytes()
    assert a == b
    assert digest_path(tmp_path / "a.pt").read_text() == digest_path(tmp_path / "b.pt").read_text() \
        == hashlib.sha256(a).hexdigest() + "\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pt", "a.pt" + DIGEST_SUFFIX, "b.pt", "b.pt" + DIGEST_SUFFIX]


def test_equal_strings_pickle_alike_whatever_their_history(tmp_path):
    """A value restored from disk holds other string objects than one built in memory: same bytes."""
    built = [{"iteration": i, "loss": 0.5} for i in range(3)]
    write_torch(tmp_path / "built.pt", {"log": built})
    restored = load_torch(tmp_path / "built.pt", weights_only=True)["log"]
    restored.append({"iteration": 3, "loss": 0.5})
    write_torch(tmp_path / "restored.pt", {"log": restored})
    write_torch(tmp_path / "whole.pt", {"log": built + [{"iteration": 3, "loss": 0.5}]})
    assert (tmp_path / "restored.pt").read_bytes() == (tmp_path / "whole.pt").read_bytes()


def test_bytes_written_unverified_are_checked(tmp_path):
    path = tmp_path / "expert.zip"
    digest = write_bytes_verified(path, b"PK\x03\x04 some zip")
    assert verify_file(path) == digest == hashlib.sha256(b"PK\x03\x04 some zip").hexdigest()
    path.write_bytes(b"PK\x03\x04 some zap")
    with pytest.raises(CorruptFileError, match="differs"):
        verify_file(path)


def test_the_message_names_the_dvc_stage_that_remakes_the_file(tmp_path):
    project = make_project_copy(tmp_path / "project", profile="smoke")  # study: reacher-3joints, seed 0; no git
    path = project / "data" / "cdpc" / "reacher-3joints" / "seed0" / "models" / "dynamics.pt"
    model = _model()
    model.save(path)
    _flip_a_weight_byte(path, model)
    with pytest.raises(CorruptFileError) as caught:
        EnsembleDynamics.load(path)
    assert str(caught.value) == (
        "corrupt file data/cdpc/reacher-3joints/seed0/models/dynamics.pt: its SHA-256 differs from the one "
        "recorded when it was written; `dvc repro models@reacher-3joints-0` remakes it")
    assert caught.value.stage == "models@reacher-3joints-0"
    checkpoint = project / "data" / "cdpc" / "reacher-3joints" / "seed0" / "decoder_no_pref" / "checkpoints" / "x.pt"
    assert io.producing_stage(checkpoint) == "decoder@reacher-3joints-0-no_pref"
    with pytest.raises(CorruptFileError, match="rerunning the stage that writes it remakes it$"):
        load_torch(project / "elsewhere.pt")  # in the project, in no stage's output
    with pytest.raises(CorruptFileError, match="rerunning the stage that writes it remakes it$"):
        load_torch(tmp_path / "nowhere.pt")  # in no DVC project
    assert io.producing_stage(ROOT / "data" / "cdpc" / "reacher-3joints" / "seed0" / "models" / "bc.pt") \
        == "models@reacher-3joints-0"  # the study itself (its dvc.yaml; the file need not exist)


def _run_child(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_a_kill_between_digest_and_payload_is_reported_never_passed(tmp_path):
    """The digest is renamed into place first: killed before the payload's rename, the old
    payload meets the new digest (a mismatch), a new file is missing: never a stale digest that passes."""
    old = tmp_path / "old.bin"
    write_bytes_verified(old, b"old bytes")
    kill_at_payload_rename = f"""
        import os, sys
        from cdpc import io
        real = os.replace
        def replace(src, dst):
            if not str(dst).endswith(io.DIGEST_SUFFIX):
                os._exit(9)  # killed after the digest's rename, before the payload's
            real(src, dst)
        io.os.replace = replace
        io.write_bytes_verified(sys.argv[1], b"new bytes")
    """
    for target in (old, tmp_path / "new.bin"):
        child = subprocess.run([sys.executable, "-c", textwrap.dedent(kill_at_payload_rename), str(target)], cwd=ROOT,
                               capture_output=True, text=True, timeout=120)
        assert child.returncode == 9, child.stderr
    assert old.read_bytes() == b"old bytes"
    with pytest.raises(CorruptFileError, match="differs"):
        verify_file(old)
    with pytest.raises(CorruptFileError, match="^missing file"):
        verify_file(tmp_path / "new.bin")
    assert len(remove_temp_files(tmp_path)) == 2  # the payloads that were never renamed


# --------------------------------------------------------------------------- byte-stable resume


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _killed_after_step(n: int, monkeypatch):
    calls, real_total = {"n": 0}, losses.total_loss

    def dies(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt("killed")
        return real_total(*args, **kwargs)

    monkeypatch.setattr(losses, "total_loss", dies)
    return lambda: monkeypatch.setattr(losses, "total_loss", real_total)


def test_a_resumed_decoder_writes_the_bytes_of_an_uninterrupted_one(toy, tmp_path, monkeypatch):  # noqa: F811
    """Every file of the out folder, training_state.pt and the hashes included: the folder's DVC hash holds."""
    dataset, labels, side, _ = toy
    train_decoder(dataset, labels.train(), side, settings(), tmp_path / "whole", seed=3, progress=False)
    revive = _killed_after_step(45, monkeypatch)  # after the checkpoint at step 40
    with pytest.raises(KeyboardInterrupt):
        train_decoder(dataset, labels.train(), side, settings(), tmp_path / "resumed", seed=3, progress=False)
    revive()
    assert (tmp_path / "resumed" / STATE_FILE).is_file()
    train_decoder(dataset, labels.train(), side, settings(), tmp_path / "resumed", seed=3, progress=False)
    whole, resumed = _files(tmp_path / "whole"), _files(tmp_path / "resumed")
    assert sorted(whole) == sorted(resumed)
    assert STATE_FILE + DIGEST_SUFFIX in whole and "checkpoints/decoder_00020.pt" + DIGEST_SUFFIX in whole
    differ = [name for name in whole if whole[name] != resumed[name]]
    assert not differ, differ


@pytest.mark.parametrize("spoil", ["state", "checkpoint", "unhashed_state"])
def test_a_corrupt_state_or_checkpoint_is_not_resumed_from(toy, tmp_path, monkeypatch, spoil):  # noqa: F811
    """Resuming past a corrupt file would keep it: the run starts afresh (warning) and remakes every file."""
    dataset, labels, side, _ = toy
    train_decoder(dataset, labels.train(), side, settings(), tmp_path / "whole", seed=3, progress=False)
    out = tmp_path / "spoilt"
    revive = _killed_after_step(45, monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        train_decoder(dataset, labels.train(), side, settings(), out, seed=3, progress=False)
    revive()
    victim = out / STATE_FILE if spoil != "checkpoint" else checkpoint_path(out, 20)
    if spoil == "unhashed_state":  # e.g. written before hashes were recorded
        digest_path(victim).unlink()
    else:
        data = bytearray(victim.read_bytes())
        data[len(data) // 2] ^= 0xFF
        victim.write_bytes(bytes(data))
    with pytest.warns(RuntimeWarning, match=f"not resuming: .*{victim.name}"):
        train_decoder(dataset, labels.train(), side, settings(), out, seed=3, progress=False)
    assert _files(out) == _files(tmp_path / "whole")


# --------------------------------------------------------------------------- temporary files


def test_atomic_path_temp_files_share_one_pattern(tmp_path):
    with atomic_path(tmp_path / "sub" / "model.pt") as tmp:
        assert tmp.parent == tmp_path / "sub"
        assert tmp.name.startswith(TEMP_PREFIX + "model.pt.") and tmp.suffix == ".pt"
        tmp.write_bytes(b"x")
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["model.pt"]


def test_remove_temp_files_clears_an_output_recursively(tmp_path):
    out = tmp_path / "out"
    keep = [out / "decoder.pt", out / "checkpoints" / "decoder_00020.pt", out / ".hidden", out / ".x.pt.notthis.pt",
            out / "cdpc-tmp-not-hidden"]
    temps = [out / f"{TEMP_PREFIX}decoder.pt.abc123.pt", out / "checkpoints" / f"{TEMP_PREFIX}training_state.pt.q.pt",
             out / "checkpoints" / ".training_state.pt.k2j_9x0a.pt",  # atomic_path's name before TEMP_PREFIX
             out / ".training_log.csv.a1b2c3d4.csv"]
    for path in keep + temps:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    (out / f"{TEMP_PREFIX}dir").mkdir()
    (out / f"{TEMP_PREFIX}dir" / "inside").write_bytes(b"1")
    removed = remove_temp_files(out)
    assert removed == sorted(temps + [out / f"{TEMP_PREFIX}dir"])
    assert sorted(p for p in out.rglob("*") if p.is_file()) == sorted(keep)
    assert remove_temp_files(out) == [] and remove_temp_files(tmp_path / "absent") == []


def test_remove_temp_files_of_a_file_output_clears_its_temp_files_beside_it(tmp_path):
    notebook = tmp_path / "0.ipynb"
    mine, other = tmp_path / f"{TEMP_PREFIX}0.ipynb.zz.ipynb", tmp_path / f"{TEMP_PREFIX}1.ipynb.zz.ipynb"
    for path in (notebook, mine, other):
        path.write_text("{}")
    assert remove_temp_files(notebook) == [mine]
    assert sorted(tmp_path.iterdir()) == sorted([notebook, other])
    assert remove_temp_files(tmp_path / "not_yet.ipynb") == []


def test_a_killed_write_leaves_a_temp_file_that_remove_temp_files_finds(tmp_path):
    """os._exit in the middle of writes: a torn 1 MB training state and a 0-byte mkstemp file."""
    out = tmp_path / "decoder_cdpc"
    write_torch(out / STATE_FILE, {"step": 1})
    before = (out / STATE_FILE).read_bytes()
    child = _run_child(f"""
        import os
        from cdpc.io import atomic_path
        with atomic_path({str(out / "checkpoints" / "decoder_00040.pt")!r}) as tmp:
            os._exit(3)  # killed at once: the 0-byte file of mkstemp
    """)
    assert child.returncode == 3, child.stderr
    child = _run_child(f"""
        import os
        from cdpc.io import atomic_path
        with atomic_path({str(out / STATE_FILE)!r}) as tmp:
            with open(tmp, "wb") as handle:
                handle.write(os.urandom(1 << 20))
                handle.flush()
                os._exit(3)  # killed in the middle of the write
    """)
    assert child.returncode == 3, child.stderr
    assert (out / STATE_FILE).read_bytes() == before and verify_file(out / STATE_FILE)  # the old state stands
    left = sorted(p for p in out.rglob("*") if p.name.startswith(TEMP_PREFIX))
    assert sorted(p.stat().st_size for p in left) == [0, 1 << 20]
    assert remove_temp_files(out) == left
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [
        "checkpoints", STATE_FILE, STATE_FILE + DIGEST_SUFFIX]

"""Files: loading only regular files (bounded, named in every error), atomic writes that
never lose an existing file, output paths checked before a run, and one-line CLI errors."""

from __future__ import annotations

import errno
import os
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fvsa_env import Scenario, _io, simulate
from fvsa_env import __main__ as cli
from tests.helpers.common import SCENARIOS, run_cli

FIG3 = SCENARIOS / "fig3_one_obstacle.toml"
SMALL = {"formation": {"shape": [[0, 0], [1, 0], [0, 1]]}, "sim": {"duration": 1.0}}


# ------------------------------------------------------------------------------ loading


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    result: list[BaseException] = []

    def load():
        try:
            Scenario.load(fifo)
        except BaseException as e:  # noqa: BLE001 - handed to the main thread
            result.append(e)

    t = threading.Thread(target=load, daemon=True)
    t.start()
    t.join(10)
    assert not t.is_alive(), "Scenario.load blocked on a FIFO"
    assert isinstance(result[0], ValueError)
    assert "not a regular file" in str(result[0]) and str(fifo) in str(result[0])


def test_device_symlink_is_refused(tmp_path):
    link = tmp_path / "zero.json"
    link.symlink_to("/dev/zero")
    with pytest.raises(ValueError, match="not a regular file") as e:
        Scenario.load(link)
    assert str(link) in str(e.value)


def test_size_limit(tmp_path, monkeypatch):
    p = tmp_path / "big.json"
    p.write_text(" " * 5000 + '{"formation": {"shape": [[0, 0], [1, 1]]}}')
    monkeypatch.setattr(_io, "MAX_INPUT_BYTES", 1000)
    with pytest.raises(ValueError, match="larger than the limit") as e:
        _io.read_text(p, "scenario file", limit=1000)
    assert str(p) in str(e.value)


@pytest.mark.parametrize(
    "content, match",
    [
        (b"\xff\xfe[formation]\n", "not UTF-8"),
        (b"[formation\n", "cannot parse toml"),
        (b"[formation]\nshape = 3\n", "formation.shape"),
    ],
)
def test_every_load_error_names_the_file(tmp_path, content, match):
    p = tmp_path / "bad.toml"
    p.write_bytes(content)
    with pytest.raises((ValueError, TypeError), match=match) as e:
        Scenario.load(p)
    assert str(p) in str(e.value)


def test_missing_and_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.toml'?: no such file"):
        Scenario.load(tmp_path / "nope.toml")
    with pytest.raises(FileNotFoundError, match="nope.toml'?: no such file"):
        Scenario.load(str(tmp_path / "nope.toml"))
    d = tmp_path / "dir.toml"
    d.mkdir()
    with pytest.raises(ValueError, match="not a regular file|cannot open"):
        Scenario.load(d)


# ------------------------------------------------------------------------------ writing


def _disk_full(monkeypatch, after: int = 10):
    """Make every write through os.fsync-backed files fail like a full disk."""
    real_fsync = os.fsync

    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", fsync)
    return real_fsync


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_failed_save_keeps_the_old_file(tmp_path, monkeypatch, suffix):
    p = tmp_path / f"s{suffix}"
    old = Scenario.load(FIG3)
    old.save(p)
    before = p.read_bytes()
    _disk_full(monkeypatch)
    with pytest.raises(OSError, match="No space") as info:
        Scenario.from_dict(SMALL).save(p)
    assert str(p) in str(info.value)  # the error names the file
    assert info.value.errno == errno.ENOSPC
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == [p.name], "a temporary file was left"


def test_save_is_complete_and_keeps_permissions(tmp_path):
    p = tmp_path / "s.json"
    s = Scenario.from_dict(SMALL)
    s.save(p)
    assert Scenario.load(p) == s
    mode = p.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


def test_rollout_save_never_leaves_a_partial_zip(tmp_path, monkeypatch):
    r = simulate(SMALL)
    p = tmp_path / "r.npz"
    _disk_full(monkeypatch)
    with pytest.raises(OSError, match="No space") as info:
        r.save(p)
    assert str(p) in str(info.value)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    r.save(p)
    with zipfile.ZipFile(p) as z:
        assert {"t.npy", "positions.npy", "metrics.npy", "scenario.npy"} <= set(z.namelist())
    with np.load(p) as z:
        assert np.array_equal(z["positions"], r.positions)


def test_writing_over_a_device_is_refused(tmp_path):
    with pytest.raises(OSError, match="not a regular file"):
        _io.write_text("/dev/full", "x")
    assert Path("/dev/full").exists() and not Path("/dev/full").is_file()


# ------------------------------------------------------------------------------ the CLI


def _run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("flag", ["--out", "--json", "--plot"])
def test_simulate_unwritable_output_is_found_before_the_run(tmp_path, capsys, monkeypatch, flag):
    ran = []
    monkeypatch.setattr("fvsa_env.scenario.simulate", lambda *a, **k: ran.append(1))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run(["simulate", FIG3, flag, blocker / "sub" / "x.npz"], capsys)
    assert code == 2
    line = _one_error_line(err)
    assert flag in line and "cannot write" in line
    assert not ran
    # a device under the name written (--out x writes x.npz, so not /dev/full itself)
    device = tmp_path / "device.npz"
    device.symlink_to("/dev/full")
    code, _, err = _run(["simulate", FIG3, flag, device], capsys)
    assert code == 2 and "not a regular file" in _one_error_line(err)


def test_simulate_json_failed_write_keeps_the_old_file(tmp_path, capsys, monkeypatch):
    js = tmp_path / "m.json"
    js.write_text("old")
    _disk_full(monkeypatch)
    code, _, err = _run(["simulate", FIG3, "--json", js, "-q"], capsys)
    line = _one_error_line(err)
    assert code == 2 and "No space left" in line and str(js) in line
    assert js.read_text() == "old"


@pytest.mark.parametrize(
    "argv, match",
    [
        (["evaluate", "--episodes", "10**12"], "--episodes"),
        (["evaluate", "--episodes", "1000000000000"], "--episodes"),
        (["evaluate", "--threads", "-1"], "--threads"),
        (["evaluate", "--num-envs", "0"], "--num-envs"),
        (["evaluate", "--max-episode-steps", "-1"], "--max-episode-steps"),
        (["simulate"], "required"),
        (["nonsense"], "invalid choice"),
        (["simulate", FIG3, "--dt", "nan"], "--dt"),
    ],
)
def test_argument_errors_are_one_line(capsys, argv, match):
    code, _, err = _run(argv, capsys)
    assert code == 2
    assert match in _one_error_line(err)


def test_evaluate_bad_output_path_before_the_run(tmp_path, capsys, monkeypatch):
    import fvsa_env.benchmark as ev

    monkeypatch.setattr(ev, "evaluate", lambda **k: pytest.fail("the run started"))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for flag in ("--json", "--csv", "--plots", "--out"):
        code, _, err = _run(["evaluate", flag, blocker / "x", "--episodes", "1"], capsys)
        assert code == 2, flag
        assert "cannot write" in _one_error_line(err)


def test_every_final_output_name_is_checked_before_the_run(tmp_path, capsys, monkeypatch):
    import fvsa_env.benchmark as ev

    # evaluate --out D writes D/results.json, D/episodes.csv and the plots: a plot's name
    # taken by a folder is found before the run, before anything is written
    monkeypatch.setattr(ev, "evaluate", lambda **k: pytest.fail("the run started"))
    d = tmp_path / "d"
    (d / "fields_grid.png").mkdir(parents=True)
    code, _, err = _run(["evaluate", "--out", d, "--episodes", "1"], capsys)
    assert code == 2 and "fields_grid.png" in _one_error_line(err)
    assert sorted(x.name for x in d.iterdir()) == ["fields_grid.png"]
    # simulate --out x writes x.npz: that is the name checked
    (tmp_path / "x.npz").mkdir()
    js = tmp_path / "m.json"
    code, _, err = _run(["simulate", FIG3, "--out", tmp_path / "x", "--json", js, "-q"], capsys)
    assert code == 2 and "x.npz" in _one_error_line(err)
    assert not js.exists()


def test_evaluate_bad_checkpoint_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip at all")
    code, _, err = _run(
        ["evaluate", "--controllers", f"learned={bad}", "--episodes", "1", "--no-progress"], capsys
    )
    assert code == 2
    line = _one_error_line(err)
    assert str(bad) in line


def test_error_messages_and_names_are_escaped(tmp_path, capsys):
    evil = "\x1b[31mred\x1b[0m\nsecond line"
    p = tmp_path / "evil.json"
    Scenario.from_dict({**SMALL, "name": evil}).save(p)
    code, out, _ = _run(["simulate", p], capsys)
    assert code == 0
    assert "\x1b" not in out and "\\x1b[31mred" in out
    assert "\x1b" not in repr(Scenario.load(p))
    bad = tmp_path / "bad\x1b[2J.toml"
    bad.write_text("[formation]\nshape = 1\n")
    code, _, err = _run(["simulate", bad], capsys)
    assert code == 2
    assert "\x1b" not in _one_error_line(err)


def test_python_dash_m_error_has_no_traceback(tmp_path):
    r = run_cli("simulate", FIG3, "--json", "/dev/full")
    assert r.returncode == 2
    assert _one_error_line(r.stderr)


def test_a_replaced_file_keeps_its_mode_links_and_read_only_files(tmp_path):
    s = Scenario.from_dict(SMALL)
    private = tmp_path / "private.toml"
    private.write_text("old")
    private.chmod(0o600)
    s.save(private)
    assert Scenario.load(private) == s
    assert private.stat().st_mode & 0o777 == 0o600  # not widened to the umask's default
    # a symlink is written through: the link stays, the file it names is replaced
    target = tmp_path / "target.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    s.save(link)
    assert link.is_symlink() and Scenario.load(target) == s
    # a file marked read-only is refused (even for root), and left as it was
    ro = tmp_path / "ro.json"
    ro.write_text("old")
    ro.chmod(0o444)
    with pytest.raises(PermissionError, match="read-only") as info:
        s.save(ro)
    assert str(ro) in str(info.value)
    assert "overwrite=True" in str(info.value)
    assert ro.read_text() == "old"
    # with overwrite=True it is replaced, and read-only again
    s.save(ro, overwrite=True)
    assert Scenario.load(ro) == s and ro.stat().st_mode & 0o777 == 0o444
    # a file with two names (a hard link) is written in place: both names see the new text
    first = tmp_path / "first.json"
    first.write_text("old")
    second = tmp_path / "second.json"
    os.link(first, second)
    s.save(first)
    assert Scenario.load(second) == s and first.stat().st_ino == second.stat().st_ino
    assert first.stat().st_nlink == 2
    assert sorted(x.name for x in tmp_path.iterdir()) == [
        "first.json",
        "link.json",
        "private.toml",
        "ro.json",
        "second.json",
        "target.json",
    ]


def test_the_command_line_refuses_symlink_and_read_only_outputs_unless_overwrite(tmp_path):
    target = tmp_path / "elsewhere.json"
    target.write_text("old")
    link = tmp_path / "m.json"
    link.symlink_to(target)
    ro = tmp_path / "ro.json"
    ro.write_text("old")
    ro.chmod(0o444)
    for out, why in ((link, "symbolic link"), (ro, "read-only")):
        r = run_cli("simulate", FIG3, "--json", str(out), "-q")
        assert r.returncode == 2 and why in r.stderr and str(out) in r.stderr, r.stderr
        assert "--overwrite" in r.stderr
        r = run_cli("simulate", FIG3, "--json", str(out), "-q", "--overwrite")
        assert r.returncode == 0, r.stderr
    assert link.is_symlink() and '"metrics"' in target.read_text()
    assert '"metrics"' in ro.read_text() and ro.stat().st_mode & 0o777 == 0o444


def test_temporaries_of_a_killed_writer_are_removed(tmp_path):
    # a writer killed mid-write (SIGKILL: no cleanup) leaves .NAME.PID.XXXX.tmp; the next
    # write of NAME removes it once that process is gone, and leaves live writers' alone
    import subprocess
    import sys

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    p = tmp_path / "r.npz"
    stale = [tmp_path / f".r.npz.{dead.pid}.abc123.tmp", tmp_path / f".r.npz.{dead.pid}.x.check"]
    live = [
        tmp_path / f".r.npz.{os.getpid()}.mine.tmp",  # this process (another thread's write)
        tmp_path / ".r.npz.1.init.tmp",  # a running process
        tmp_path / ".other.npz.999999999.x.tmp",  # another target's
        tmp_path / ".r.npz.notapid.tmp",  # not of this naming
    ]
    for f in stale + live:
        f.write_bytes(b"partial")
    simulate(SMALL).save(p)
    left = {x.name for x in tmp_path.iterdir()}
    assert left == {"r.npz", *(f.name for f in live)}

"""Writes that survive the machine (issue 26): a full disk, SIGTERM and SIGHUP, stale temporaries, `--overwrite`.

After every failure the directory holds exactly what it held before (names, bytes, modes,
hidden entries included).  The full-disk cases run on a real tmpfs of a few hundred kB
where this process may mount one (root); elsewhere they are skipped, and the same path
is taken by a write that raises ``ENOSPC`` (monkeypatched).
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from formationkit.cli import app
from formationkit.io import atomic

runner = CliRunner()
QUICK = ["--set", "simulation.t_end=0.2", "--set", "simulation.engine=numpy", "--no-figures"]
SRC = str(Path(__file__).resolve().parents[1] / "src")


def snapshot(root: Path) -> dict[str, tuple]:
    entries = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            data = p.read_bytes() if p.is_file() else None
            entries[str(p.relative_to(root))] = (p.is_dir(), data, p.stat().st_mode)
    return entries


def fake_run(path: Path, *extra: str) -> Path:
    """A directory with a run directory's layout (what ``run --overwrite`` may replace)."""
    (path / "figures").mkdir(parents=True)
    for name in ("plan.json", "metrics.json", "scenario.resolved.toml", *extra):
        (path / name).write_text(f"the previous run's {name}\n")
    (path / "figures" / "a.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return path


def cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.run(
        [sys.executable, "-c", _MAIN, *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


_MAIN = "import sys; from formationkit.cli import app; sys.argv[0] = 'formationkit'; app()"


# ---------------------------------------------------------------------------------------------- a full disk
@pytest.fixture
def tiny_disk(tmp_path):
    """A 128 kB tmpfs (root only), unmounted afterwards."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=128k", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.parametrize("existing", [False, True], ids=["new", "overwrite"])
def test_a_full_disk_is_one_clear_error_and_leaves_the_directory_as_it_was(tiny_disk, existing):
    if existing:
        fake_run(tiny_disk / "out")
    before = snapshot(tiny_disk)
    args = ["run", "ch4-ex1", "-o", "out", "--set", "simulation.t_end=6", "--set", "simulation.engine=numpy"]
    done = cli(*args, *(["--overwrite"] if existing else []), cwd=tiny_disk)
    assert done.returncode == 2, (done.returncode, done.stderr)  # not 139 (h5py's segmentation fault)
    assert "no space left on device" in done.stderr
    assert "cannot write out" in done.stderr
    assert ".tmp" not in done.stderr and "Traceback" not in done.stderr and "h5py" not in done.stderr
    assert snapshot(tiny_disk) == before


def test_enospc_while_writing_the_trajectory_names_the_users_path(tmp_path, monkeypatch):
    """Where no tmpfs can be mounted: the write that meets a full disk, simulated."""
    from formationkit.io import netcdf

    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out")
    before = snapshot(tmp_path)

    class Full:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(netcdf, "open", Full, raising=False)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 2, result.output
    assert "cannot write out" in result.stderr and "no space left on device" in result.stderr
    assert ".tmp" not in result.stderr
    assert snapshot(tmp_path) == before


def test_an_error_inside_a_temporary_directory_names_the_users_path(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(atomic.OutputError) as caught, atomic.atomic_directory(target) as tmp:
        (tmp / "sub").write_text("a file where a directory is expected")
        atomic.write_text(tmp / "sub" / "x.json", "{}")
    assert str(target / "sub" / "x.json") in str(caught.value) and ".tmp" not in str(caught.value)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------- signals
@pytest.mark.parametrize("delay", [0.5, 2.0, 5.0], ids=["starting", "designing", "simulating"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_during_a_run_is_a_clean_exit(tmp_path, delay, sig):
    fake_run(tmp_path / "out")
    before = snapshot(tmp_path)
    env = {**os.environ, "PYTHONPATH": SRC}
    args = ["run", "ch4-ex1", "-o", "out", "--overwrite", "--set", "simulation.t_end=2000"]
    process = subprocess.Popen(
        [sys.executable, "-c", _MAIN, *args, "--set", "simulation.engine=numpy"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode in (128 + sig, -sig), (process.returncode, stderr)
    if process.returncode == 128 + sig:  # the handler was installed: one line, no traceback
        assert f"terminated by {signal.Signals(sig).name}" in stderr
        assert "Traceback" not in stderr
    assert snapshot(tmp_path) == before


def test_sigterm_while_writing_the_run_directory_removes_the_temporary(tmp_path, monkeypatch):
    from formationkit.io import netcdf

    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out")
    before = snapshot(tmp_path)
    real = netcdf.write_dataset

    def terminated(ds, path):
        real(ds, path)
        os.kill(os.getpid(), signal.SIGTERM)  # the handler raises in this thread, here
        time.sleep(5)

    monkeypatch.setattr(netcdf, "write_dataset", terminated)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 143, result.output
    assert "terminated by SIGTERM" in result.stderr
    assert snapshot(tmp_path) == before
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL or callable(signal.getsignal(signal.SIGTERM))


def test_sigterm_during_the_final_rename_is_held_until_it_is_done(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out")
    real = atomic._replace

    def replace(tmp, target, overwrite):
        if target.name == "out":  # the run directory's rename (not that of a file inside it)
            os.kill(os.getpid(), signal.SIGTERM)
        real(tmp, target, overwrite)

    monkeypatch.setattr(atomic, "_replace", replace)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 143, result.output
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert names == {"scenario.resolved.toml", "plan.json", "trajectory.nc", "metrics.json"}  # the new run, whole
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary, no old copy


# ---------------------------------------------------------------------------------------------- stale temporaries
def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_next_write_removes_the_temporaries_a_killed_process_left(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stale = [f".out.fk{_dead_pid()}-abcdefgh.tmp", ".out.k2j4h5g6.tmp", f".out.fk{_dead_pid()}-zzzzzzzz.old"]
    alive = [f".out.fk{os.getppid()}-abcdefgh.tmp", ".other.abcdefgh.tmp", ".out.notes"]  # not ours to remove
    for name in stale + alive:
        (tmp_path / name).mkdir()
        (tmp_path / name / "half.nc").write_bytes(b"x" * 100)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", *QUICK])
    assert result.exit_code == 0, result.output
    assert "removed 3 temporary outputs of out" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "out") == sorted(alive)


def test_a_sigkilled_run_leaves_a_temporary_the_next_run_removes(tmp_path):
    env = {**os.environ, "PYTHONPATH": SRC}
    process = subprocess.Popen(
        [sys.executable, "-c", _MAIN, "run", "ch4-ex1", "-o", "out", "--set", "simulation.t_end=2000"]
        + ["--set", "simulation.engine=numpy"],
        cwd=tmp_path,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not any(p.name.startswith(".out.fk") for p in tmp_path.iterdir()):
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.1)
    process.kill()
    process.wait()
    assert any(p.name.startswith(".out.fk") for p in tmp_path.iterdir())  # SIGKILL cannot be handled
    done = cli("run", "ch4-ex1", "-o", "out", *QUICK, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "removed 1 temporary output of out" in done.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_temporary_names_carry_the_process_id(tmp_path):
    with atomic.atomic_file(tmp_path / "a.json") as tmp:
        assert tmp.name.startswith(f".a.json.fk{os.getpid()}-") and atomic.is_temporary_name(tmp.name)
        assert atomic.remove_stale_temporaries(tmp_path / "a.json") == []  # this process's own is kept
        tmp.write_text("{}")
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


# ---------------------------------------------------------------------------------------------- --overwrite
def test_overwrite_refuses_a_directory_formationkit_did_not_write(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mydata").mkdir()
    (tmp_path / "mydata" / "thesis.tex").write_text("three years of work")
    before = snapshot(tmp_path)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "mydata", "--overwrite", *QUICK])
    assert result.exit_code == 2, result.output
    assert "mydata is not a run directory formationkit wrote" in result.stderr
    assert "would delete thesis.tex" in result.stderr
    assert snapshot(tmp_path) == before


def test_overwrite_refuses_a_run_directory_with_the_users_files_in_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out", "notes.txt")
    (tmp_path / "out" / "figures" / "drawing.svg").write_text("<svg/>")
    (tmp_path / "out" / "data").mkdir()
    before = snapshot(tmp_path)
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 2, result.output
    for name in ("notes.txt", "figures/drawing.svg", "data/"):
        assert name in result.stderr
    assert snapshot(tmp_path) == before


def test_rerunning_into_a_run_directory_reports_the_viewer_and_animations_it_replaces(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out", "viewer.html", "animation.gif")
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 0, result.output
    assert "viewer.html, animation.gif of the previous run in out went with it" in result.stderr
    assert "'formationkit view out'" in result.stderr and "'formationkit animate out'" in result.stderr
    assert not (tmp_path / "out" / "viewer.html").exists()


def test_overwrite_that_could_not_remove_the_old_output_refuses_first(tmp_path, monkeypatch):
    """A directory whose entries cannot be removed (no write permission; root is never refused,
    so the permission is simulated) is refused before any work, exit 2, nothing changed."""
    monkeypatch.chdir(tmp_path)
    fake_run(tmp_path / "out")
    before = snapshot(tmp_path)
    locked = str(tmp_path / "out" / "figures")
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode, **k: False if os.path.abspath(p) == locked else real(p, mode, **k)
    )
    result = runner.invoke(app, ["run", "ch4-ex1", "-o", "out", "--overwrite", *QUICK])
    assert result.exit_code == 2, result.output
    assert "cannot replace out" in result.stderr and "figures is not writable" in result.stderr
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("delay", [1.0, 8.0], ids=["preparing", "running"])
def test_sigterm_during_a_sweep_keeps_finished_rows_and_leaves_no_temporary(tmp_path, delay):
    (tmp_path / "s.toml").write_text(
        'scenario = "ch4-ex1"\nseeds = 6\n[set]\n"simulation.t_end" = 30.0\n"simulation.engine" = "numpy"\n'
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    args = ["sweep", "s.toml", "-o", "sw", "--workers", "1", "--no-figures"]
    process = subprocess.Popen(
        [sys.executable, "-c", _MAIN, *args], cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True
    )
    time.sleep(delay)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=180)
    assert process.returncode in (143, 0), (process.returncode, stderr)  # 0: it finished first
    assert "Traceback" not in stderr and "leaked" not in stderr, stderr
    leftovers = [p for p in tmp_path.rglob(".*") if atomic.is_temporary_name(p.name)]
    assert leftovers == []
    if process.returncode == 143:
        assert "terminated by SIGTERM" in stderr
        if (tmp_path / "sw").exists():
            assert "rerun the same command to resume" in stderr

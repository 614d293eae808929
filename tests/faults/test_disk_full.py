"""The disk fills during a session: a small filesystem (tmpfs, where this may mount one) and a
size-limited file (RLIMIT_FSIZE, anywhere). A clear error naming the cause, a safe stop, and the data
written up to then readable."""

from __future__ import annotations

import resource
import signal
import subprocess
import time

import pytest

from rig.cli import main as rig_main

from .harness import assert_contiguous, read_session, record, run_cli, status_of, wait_for

pytestmark = pytest.mark.timeout(120)

LIMIT_BYTES = 3 * 1024 * 1024  # a few seconds of a session


def limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT_BYTES, LIMIT_BYTES))


@pytest.fixture
def small_disk(tmp_path, request):
    if request.param == "tmpfs":
        mount = tmp_path / "disk"
        mount.mkdir()
        made = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={LIMIT_BYTES}", "tmpfs", str(mount)],
                              capture_output=True, text=True)
        if made.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs here: {made.stderr.strip()}")
        yield mount, {}, "No space left on device", "tmpfs"
        subprocess.run(["umount", "-l", str(mount)], check=False)
    else:
        yield tmp_path, {"preexec_fn": limit_file_size}, "File too large", "RLIMIT_FSIZE"


@pytest.mark.timeout(360)
@pytest.mark.parametrize("small_disk", ["tmpfs", "file size limit"], indirect=True)
def test_a_full_disk_is_a_clear_error_a_safe_stop_and_readable_data(small_disk, tmp_path):
    where, popen, cause, kind = small_disk
    out = where / "s"
    proc = run_cli(out, "--duration", "60", "--viewer", "none", "--set", "run.taper_s=0.5", **popen)
    try:
        # the session's own start, not the command's: a cold numba cache compiles first (it took
        # 55 s from the command here, the session itself about 15)
        wait_for(lambda: proc.poll() is not None or (status_of(out) or {}).get("state") == "running", 240,
                 "the session never started")
        started = time.monotonic()
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    took = time.monotonic() - started
    assert proc.returncode == 1, stderr
    assert cause in stderr and "session.h5" in stderr  # the cause and the file, not a traceback alone
    assert took < 50  # stopped well before the 60 s
    f = read_session(out / "session.h5")  # what was flushed before the disk filled
    n = len(f.signals["time"])
    assert n > 1000
    assert_contiguous(f.signals["time"])
    copy = tmp_path / "recovered.h5"
    assert rig_main(["recover", str(out / "session.h5"), "--out", str(copy)]) == 0
    copy.unlink()
    assert "Traceback" not in stderr
    record(f"disk full ({kind} {LIMIT_BYTES >> 20} MiB)",
           kept=f"{n} rows ({n / 1000:.1f} s) readable", outcome=cause)

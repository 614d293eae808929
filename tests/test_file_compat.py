"""Session files open in HDF5 tools this project did not write: Debian's h5ls/h5dump (HDF5 1.10),
the library most lab tools (MATLAB, HDFView, PyTables) of that generation are built on."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import h5py
import numpy as np
import pytest

from daq.channels import GROUPS
from daq.session import recover
from rig.cli import main

pytestmark = pytest.mark.timeout(120)

H5DUMP = shutil.which("h5dump")
H5LS = shutil.which("h5ls")
if not (H5DUMP and H5LS):
    if os.environ.get("RIG_REQUIRE_H5TOOLS"):  # CI installs them (.ci/run): missing there is a failure
        raise RuntimeError("h5dump/h5ls not found although RIG_REQUIRE_H5TOOLS is set (apt-get install hdf5-tools)")
    pytest.skip("Debian's hdf5-tools (h5dump, h5ls) are not installed: `make tools` installs them",
                allow_module_level=True)


@pytest.fixture(scope="module")
def lockstep_session(tmp_path_factory):
    path = tmp_path_factory.mktemp("lockstep") / "session.h5"
    assert main(["sim", "--duration", "3", "--damping", "adaptive", "--out", str(path)]) == 0
    return path


@pytest.fixture(params=["realtime", "lockstep", "recovered"])
def session_file(request, short_mock_run, lockstep_session, tmp_path):
    if request.param == "lockstep":
        return lockstep_session
    if request.param == "recovered":  # `rig recover`'s copy
        recover(short_mock_run / "session.h5", tmp_path / "recovered.h5")
        return tmp_path / "recovered.h5"
    return short_mock_run / "session.h5"


def contract_datasets(f: h5py.File) -> set[str]:
    names = {f"/{group}/{c.name}" for group, columns in GROUPS.items() for c in columns} | {"/events"}
    names |= {f"/truth/{name}" for name in f["truth"]}  # mock and lockstep sessions have a /truth group
    return names


def test_h5ls_lists_every_dataset_of_the_contract(session_file):
    listing = subprocess.run([H5LS, "-r", str(session_file)], capture_output=True, text=True, timeout=60)
    assert listing.returncode == 0, listing.stderr
    assert "ERROR" not in listing.stdout, listing.stdout
    listed = {line.split()[0] for line in listing.stdout.splitlines() if " Dataset " in line}
    with h5py.File(session_file, "r") as f:
        assert f.attrs["mode"] in ("realtime", "lockstep")
        expected = contract_datasets(f)
        rows = {name: f[name].shape[0] for name in expected}
    assert expected <= listed, sorted(expected - listed)
    for line in listing.stdout.splitlines():  # the extent h5ls reads is the one h5py reads
        name, kind, extent = (line.split(None, 2) + ["", ""])[:3]
        if name in rows:
            assert kind == "Dataset" and extent.startswith(f"{{{rows[name]}/"), line


def test_h5dump_dumps_the_whole_file_without_error(session_file):
    dump = subprocess.run([H5DUMP, str(session_file)], capture_output=True, text=True, timeout=100)
    assert dump.returncode == 0, dump.stderr[-2000:]
    assert "error" not in dump.stderr.lower() and "unable to print" not in dump.stdout


def dumped_values(path, dataset: str, start: int, count: int) -> list[str]:
    """The values h5dump prints for `count` rows of a 1-D dataset from `start` (full precision)."""
    out = subprocess.run([H5DUMP, "-d", dataset, "-s", str(start), "-c", str(count), "-m", "%.17g", "-y",
                          str(path)], capture_output=True, text=True, timeout=60, check=True).stdout
    data = out.split("DATA {", 1)[1].split("}", 1)[0]
    return [v for v in re.split(r"[\s,]+", data) if v]


def test_values_h5dump_prints_are_the_ones_h5py_reads(session_file):
    with h5py.File(session_file, "r") as f:
        n = f["signals/time"].shape[0]
        start = n // 2
        for name in ("/signals/time", "/signals/a_wheel", "/estimates/frequency_hz", "/control/damping"):
            ours = f[name][start:start + 5]
            theirs = np.array([float(v) for v in dumped_values(session_file, name, start, 5)])
            np.testing.assert_array_equal(theirs, ours, err_msg=name)
        # an enum column prints as its names, a bool (h5py's enum) as FALSE/TRUE
        criteria = h5py.check_enum_dtype(f["control/criterion"].dtype)
        by_code = {code: name for name, code in criteria.items()}
        want = [by_code[int(c)] for c in f["control/criterion"][start:start + 3]]
        assert dumped_values(session_file, "/control/criterion", start, 3) == want
        valid = ["TRUE" if v else "FALSE" for v in f["estimates/valid"][start:start + 3]]
        assert dumped_values(session_file, "/estimates/valid", start, 3) == valid
        first_event = f["events"][0]["message"].decode()
    events = subprocess.run([H5DUMP, "-d", "/events", "-c", "1", str(session_file)], capture_output=True,
                            text=True, timeout=60, check=True).stdout
    assert first_event[:60] in events

"""`rig identify`: run an identifier offline over a recorded wheel acceleration.

Needs nothing of the input but /signals/time, /signals/a_wheel and the root attribute
sample_rate_hz; reads and writes block by block (constant memory for any length). The output is a
session file whose /estimates follow the contract; when the input has /truth/frequency_hz the
estimates are compared with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.identifier import Identifier
from daq.session import SessionWriter, open_session

from .config import Config
from .lockstep import software_version

BLOCK = 65536


@dataclass(frozen=True)
class IdentifySummary:
    samples: int
    valid_fraction: float
    refused_samples: int
    # against /truth where the input has it (NaN otherwise): median |error| and share within 2 %
    median_error: float
    within_2_percent: float


def identify(source: str | Path, out: str | Path, identifier: str, config: Config,
             progress=None) -> IdentifySummary:
    source = Path(source)
    with open_session(source, require_format=False) as f:
        for name in ("signals/time", "signals/a_wheel"):
            if name not in f:
                raise KeyError(f"{source}: has no /{name}")
        if "sample_rate_hz" not in f.attrs:
            raise KeyError(f"{source}: has no sample_rate_hz attribute")
        fs = float(f.attrs["sample_rate_hz"])
        time_ds = f["signals/time"]
        a_ds = f["signals/a_wheel"]
        truth = f["truth/frequency_hz"] if "truth/frequency_hz" in f else None
        n = a_ds.shape[0]
        c = config.controller
        idf = Identifier(identifier, fs, c.min_frequency_hz, c.max_frequency_hz, c.amplitude_window_s,
                         c.amplitude_gate_m_s2)
        mode = str(f.attrs.get("mode", "lockstep"))
        backend = str(f.attrs.get("backend", "mock"))
        valid_count = 0
        errors: list[np.ndarray] = []
        with SessionWriter(out, mode=mode if mode in ("lockstep", "realtime") else "lockstep",
                           backend=backend if backend in ("mock", "rig") else "mock", sample_rate_hz=fs,
                           config_toml=config.to_toml(), software_version=software_version()) as writer:
            writer.file.attrs["source_session"] = str(source)
            writer.file.attrs["identifier"] = identifier
            writer.event(0.0, "info", "identify", f"identifier {identifier} over {source} ({n} samples)")
            for start in range(0, n, BLOCK):
                stop = min(start + BLOCK, n)
                t = time_ds[start:stop]
                freq, amp, valid = idf.update(a_ds[start:stop])
                writer.append("estimates", time=t, frequency_hz=freq, amplitude=amp, valid=valid)
                valid_count += int(valid.sum())
                if truth is not None:
                    true_f = truth[start:stop]
                    ok = valid & np.isfinite(true_f)
                    errors.append(np.abs(freq[ok] / true_f[ok] - 1.0))
                if progress is not None:
                    progress(stop, n)
    err = np.concatenate(errors) if errors else np.array([])
    return IdentifySummary(
        samples=n, valid_fraction=valid_count / n if n else 0.0, refused_samples=idf.refused_samples,
        median_error=float(np.median(err)) if err.size else float("nan"),
        within_2_percent=float(np.mean(err < 0.02)) if err.size else float("nan"))

"""`rig identify`: run the damping controller offline over a recorded wheel acceleration.

Needs nothing of the input but /signals/time, /signals/a_wheel and the root attribute
sample_rate_hz; reads and writes block by block (constant memory for any length). The controller
is the configured adaptive one with the chosen identifier, called as in real time and lockstep; the
output is a session file whose /estimates are its identifier's and /control the commands it would
have given (a_body and defl_susp, for its gate's fallbacks, read where the input has them). When
the input has /truth/frequency_hz the estimates are compared with it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daq.channels import CRITERIA, MODES
from daq.session import SessionWriter, open_session

from .config import Config
from .lockstep import software_version
from .strategies import make_damping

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
        others = {name: f[f"signals/{name}"] for name in ("a_body", "defl_susp") if f"signals/{name}" in f}
        at_fs = dataclasses.replace(config, session=dataclasses.replace(config.session, sample_rate_hz=fs))
        ctrl = make_damping(at_fs, "adaptive", identifier=identifier)
        mode_code, criterion_code = MODES.index(ctrl.mode), CRITERIA.index(ctrl.criterion_in_force)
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
                a_body, defl_susp = (others[name][start:stop] if name in others else np.zeros(stop - start)
                                     for name in ("a_body", "defl_susp"))
                u, freq, amp, valid, points_amp = ctrl.update_block(t, a_ds[start:stop], a_body, defl_susp)
                writer.append("estimates", time=t, frequency_hz=freq, amplitude=amp, valid=valid,
                              points_amplitude_m=points_amp)
                writer.append("control", time=t, damping=u, criterion=np.full(len(t), criterion_code, np.uint8),
                              mode=np.full(len(t), mode_code, np.uint8))
                valid_count += int(valid.sum())
                if truth is not None:
                    true_f = truth[start:stop]
                    ok = valid & np.isfinite(true_f)
                    errors.append(np.abs(freq[ok] / true_f[ok] - 1.0))
                if progress is not None:
                    progress(stop, n)
    err = np.concatenate(errors) if errors else np.array([])
    return IdentifySummary(
        samples=n, valid_fraction=valid_count / n if n else 0.0, refused_samples=ctrl.identifier.refused_samples,
        median_error=float(np.median(err)) if err.size else float("nan"),
        within_2_percent=float(np.mean(err < 0.02)) if err.size else float("nan"))

"""`rig identify`: run the damping controller offline over a recorded wheel acceleration.

Needs nothing of the input but /signals/time, /signals/a_wheel and the root attribute
sample_rate_hz; reads and writes block by block (constant memory for any length). The controller
is the configured adaptive one with the chosen identifier, called as in real time and lockstep; the
output is a session file whose /estimates are its identifier's and /control the commands it would
have given (a_body and defl_susp read where the input has them: the identifier's low channels time the
road's acceleration reconstructed with the body's, and without it the wheel's). When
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
    # the longest stretch of valid estimates more than 2 % off /truth (None without truth or none):
    # the summary's shares alone hid a 10 s lock on a stuck suspension's ringing at 4.2 Hz
    longest_off: OffStretch | None = None


@dataclass(frozen=True)
class OffStretch:
    start_s: float
    duration_s: float
    estimate_hz: float  # the median estimate over the stretch
    truth_hz: float  # and the input's


class _OffStretches:
    """The longest run of consecutive valid samples more than OFF off the truth, fed block by block
    (a run may span blocks; an invalid sample, or one within OFF, ends it)."""

    OFF = 0.02

    def __init__(self, sample_rate_hz: float):
        self.fs = sample_rate_hz
        self.pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # the open run: t, estimate, truth
        self.longest: OffStretch | None = None

    def feed(self, t: np.ndarray, f: np.ndarray, true_f: np.ndarray, valid: np.ndarray) -> None:
        with np.errstate(invalid="ignore", divide="ignore"):
            off = valid & np.isfinite(true_f) & (np.abs(f / true_f - 1.0) > self.OFF)
        if len(off) and not off[0]:
            self._close()  # the open run ended with the last block
        edges = np.flatnonzero(np.diff(np.r_[0, off.astype(np.int8), 0]))
        for a, b in zip(edges[0::2], edges[1::2], strict=True):
            self.pieces.append((t[a:b], f[a:b], true_f[a:b]))
            if b < len(off):
                self._close()

    def _close(self) -> None:
        if not self.pieces:
            return
        t, f, true_f = (np.concatenate(p) for p in zip(*self.pieces, strict=True))
        self.pieces = []
        duration = len(t) / self.fs
        if self.longest is None or duration > self.longest.duration_s:
            self.longest = OffStretch(float(t[0]), duration, float(np.median(f)), float(np.median(true_f)))

    def result(self) -> OffStretch | None:
        self._close()
        return self.longest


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
        if "a_body" not in others:
            ctrl.identifier.time_the_wheel()  # no road's acceleration without the body's
        mode_code, criterion_code = MODES.index(ctrl.mode), CRITERIA.index(ctrl.criterion_in_force)
        mode = str(f.attrs.get("mode", "lockstep"))
        backend = str(f.attrs.get("backend", "mock"))
        valid_count = 0
        errors: list[np.ndarray] = []
        stretches = _OffStretches(fs)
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
                    stretches.feed(t, freq, true_f, valid)
                if progress is not None:
                    progress(stop, n)
    err = np.concatenate(errors) if errors else np.array([])
    return IdentifySummary(
        samples=n, valid_fraction=valid_count / n if n else 0.0, refused_samples=ctrl.identifier.refused_samples,
        median_error=float(np.median(err)) if err.size else float("nan"),
        within_2_percent=float(np.mean(err < 0.02)) if err.size else float("nan"),
        longest_off=stretches.result() if truth is not None else None)

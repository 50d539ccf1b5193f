"""Real ArduPilot SITL processes: where the binaries are, one instance started and stopped.

The binaries (ArduRover, ArduPlane SITL; ../shared/sitl/README.md) live outside the repository
and are never copied into it. :func:`find_sitl_dir` looks, in order, at ``$COMPANION_SITL_DIR``,
``<repo>/../shared/sitl`` and ``/work/shared/sitl`` (this workplace's shared folder, so a fresh
clone elsewhere still finds them); :func:`sitl_missing_reason` says why none was found.

    with SitlProcess(SitlConfig("rover", instance=3, speedup=10, companion_port=14703)) as sitl:
        sitl.gcs_conn          # "tcp:127.0.0.1:5790": serial0, where a ground station connects
        ...                    # the companion listens on udp:14703 (serial1 sends there)

Each instance runs in its own temporary working directory (SITL writes eeprom.bin and logs/
there) and its own process group, ended by that group. ``-I N`` moves every TCP port by 10 N,
so instances side by side need distinct N. SITL's clock is synthetic: under load it runs slower
than ``speedup``, never skips; MAVLink timestamps are simulated time.

Parameters: ArduPilot's own defaults file for the model, then ours (:data:`VEHICLES`), written
to ``ours.parm`` in the working directory; ``-w`` wipes stored parameters at every start.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from sim.errors import SimError

ENV_DIR = "COMPANION_SITL_DIR"
_REPO = Path(__file__).resolve().parents[1]
_CANDIDATES = (_REPO.parent / "shared" / "sitl", Path("/work/shared/sitl"))

# The study's runway threshold (KMWH 04), heading 53.7 deg, elevation 360 m.
KMWH_HOME = (47.196890, -119.332600, 360.0, 53.7)


@dataclass(frozen=True)
class VehicleSpec:
    """One SITL vehicle: binary, physics model, ArduPilot's defaults file and our parameters.

    ``params`` are ours, on top of ArduPilot's defaults, each for a reason (``LOG_BACKEND_TYPE
    0`` on both: no dataflash logs filling the working directory during long campaigns):
    - rover: ``RC1_DZ 0`` (steering dead zone, default 30 us, would swallow small commands),
      ``ACRO_TURN_RATE 45`` (deg/s at full stick: the driver commands turn rates in ACRO, 45
      covers the study's 20 deg steering at up to 6 m/s with 0.09 deg/s per us);
    - plane (``plane-steering``): nose-wheel steering on servo 5 (``SERVO5_FUNCTION 26``),
      ground steering below 5 m (``GROUND_STEER_ALT 5``) at ``GROUND_STEER_DPS`` deg/s full
      rudder, ``STEER2SRV_P 19.5`` (the steering controller's turning-circle diameter, m: the
      model's nose wheel turns at 4.0 deg/s per m/s at full rudder, measured; the default 1.8
      leaves the controller to its integrator, ~4 s of lag), ``RC4_DZ 0``, and no throttle
      failsafe (RC comes from overrides, not a radio).
    """

    name: str
    binary: str
    model: str
    defaults: str
    params: tuple[tuple[str, float], ...] = ()


# serial0's default streams off (MAV1_* per-group rates: MAVLink instance 1 is serial0; before
# ArduPilot 4.7 these were SR0_*): the ground station asks for exactly
# what it reads (sim/sitl_session.py). A reader that falls behind fills SITL's transmit buffer,
# and ArduPilot then drops what does not fit, COMMAND_ACKs included (measured: ~1 run in 15
# lost an ACK at 10x with the ~25 default 1 Hz streams on a loaded machine).
_GCS_STREAMS_OFF = tuple(
    (f"MAV1_{g}", 0)
    for g in ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2")
    + ("EXTRA3", "PARAMS", "ADSB")
)

VEHICLES: Mapping[str, VehicleSpec] = {
    "rover": VehicleSpec(
        "rover",
        "ardurover",
        "rover",
        "rover.parm",
        (
            ("RC1_DZ", 0),
            ("RC3_DZ", 0),
            ("ACRO_TURN_RATE", 45),
            ("LOG_BACKEND_TYPE", 0),
            *_GCS_STREAMS_OFF,
        ),
    ),
    "plane": VehicleSpec(
        "plane",
        "arduplane",
        "plane-steering",
        "plane.parm",
        (
            ("SERVO5_FUNCTION", 26),
            ("GROUND_STEER_ALT", 5),
            ("GROUND_STEER_DPS", 45),
            ("STEER2SRV_P", 19.5),
            ("RC4_DZ", 0),
            ("THR_FAILSAFE", 0),
            ("LOG_BACKEND_TYPE", 0),
            *_GCS_STREAMS_OFF,
        ),
    ),
}


def _valid_dir(d: Path) -> bool:
    return all((d / VEHICLES[v].binary).is_file() for v in VEHICLES)


def find_sitl_dir() -> Path | None:
    """The folder holding ``ardurover`` and ``arduplane`` (module doc), or None."""
    env = os.environ.get(ENV_DIR)
    if env:
        d = Path(env).expanduser()
        return d if _valid_dir(d) else None
    return next((d for d in _CANDIDATES if _valid_dir(d)), None)


def sitl_missing_reason() -> str | None:
    """None when the SITL binaries are here, else one line saying where we looked."""
    if find_sitl_dir() is not None:
        return None
    env = os.environ.get(ENV_DIR)
    where = [f"${ENV_DIR}={env}"] if env else [str(d) for d in _CANDIDATES]
    return "ArduPilot SITL binaries (ardurover, arduplane) not found in " + ", ".join(where)


def gcs_port(instance: int) -> int:
    """SITL's serial0 TCP port for instance N (5760 + 10 N)."""
    return 5760 + 10 * instance


def _tcp_free(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


class InstanceLease:
    """An instance number nobody else on this machine uses while the lease is held: its
    serial0/serial2 TCP ports are free and a lock file in the temp folder is ours (several
    test sessions and benchmarks may run SITL side by side)."""

    def __init__(self, first: int = 10, last: int = 49) -> None:
        import fcntl
        import random

        order = list(range(first, last + 1))
        random.Random(os.getpid()).shuffle(order)
        for n in order:
            f = open(Path(tempfile.gettempdir()) / f"companion-sitl-{n}.lock", "w")  # noqa: SIM115
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            if _tcp_free(gcs_port(n)) and _tcp_free(gcs_port(n) + 3):
                self.instance, self._file = n, f
                return
            f.close()
        raise SimError(f"no free SITL instance in {first}..{last} (all ports or locks taken)")

    def release(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


@dataclass(frozen=True)
class SitlConfig:
    """One SITL instance. ``companion_port``: the UDP port serial1 sends to (the companion's
    ``--conn udp:PORT``); ``home``: (lat_deg, lon_deg, alt_m, heading_deg) where the vehicle
    starts; ``params``: more parameters, applied after the vehicle's own; ``start_time_s``:
    simulated UTC at boot (Unix seconds; None: SITL's default, the wall clock)."""

    vehicle: str
    instance: int = 0
    speedup: float = 10.0
    companion_port: int = 14550
    home: tuple[float, float, float, float] = KMWH_HOME
    params: tuple[tuple[str, float], ...] = ()
    start_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.vehicle not in VEHICLES:
            raise SimError(f"SITL vehicle {self.vehicle!r}: expected one of {sorted(VEHICLES)}")
        if not 0 <= self.instance <= 50:
            raise SimError(f"SITL instance {self.instance}: expected 0..50")
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise SimError(f"SITL speedup {self.speedup}: expected > 0")

    @property
    def spec(self) -> VehicleSpec:
        return VEHICLES[self.vehicle]


@dataclass
class SitlProcess:
    """A running SITL instance (module doc). ``start()``/``stop()`` or a ``with`` block."""

    config: SitlConfig
    sitl_dir: Path | None = None
    workdir: Path | None = None
    keep_workdir: bool = False
    proc: subprocess.Popen | None = field(default=None, init=False)
    _own_dir: bool = field(default=False, init=False)

    @property
    def gcs_conn(self) -> str:
        """Connection string of serial0 (TCP, where a ground station connects)."""
        return f"tcp:127.0.0.1:{gcs_port(self.config.instance)}"

    @property
    def serial2_conn(self) -> str:
        """Connection string of serial2 (TCP, a second MAVLink client)."""
        return f"tcp:127.0.0.1:{gcs_port(self.config.instance) + 3}"

    def command(self) -> list[str]:
        c, spec = self.config, self.config.spec
        d = self.sitl_dir
        assert d is not None and self.workdir is not None
        ours = self.workdir / "ours.parm"
        lat, lon, alt, hdg = c.home
        cmd = [
            str(d / spec.binary),
            "--model",
            spec.model,
            "--speedup",
            f"{c.speedup:g}",
            "--defaults",
            f"{d / spec.defaults},{ours}",
            f"-I{c.instance}",
            "--home",
            f"{lat:.8f},{lon:.8f},{alt:.2f},{hdg:.3f}",
            "--serial0",
            "tcp:0",
            "--serial1",
            f"udpclient:127.0.0.1:{c.companion_port}",
            "-w",
        ]
        if c.start_time_s is not None:
            cmd += ["--start-time", f"{int(c.start_time_s)}"]
        return cmd

    def start(self) -> SitlProcess:
        if self.proc is not None:
            raise SimError("SITL already started")
        if self.sitl_dir is None:
            self.sitl_dir = find_sitl_dir()
            if self.sitl_dir is None:
                raise SimError(sitl_missing_reason() or "SITL binaries not found")
        if self.workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix=f"sitl-{self.config.vehicle}-"))
            self._own_dir = True
        params = (*self.config.spec.params, *self.config.params)
        (self.workdir / "ours.parm").write_text("".join(f"{k} {v:g}\n" for k, v in params))
        out = open(self.workdir / "sitl.out", "wb")  # noqa: SIM115 - the child owns it
        try:
            self.proc = subprocess.Popen(
                self.command(),
                cwd=self.workdir,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # own process group: stop() ends it and its children
            )
        finally:
            out.close()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the instance's process group (SIGSTOP/SIGCONT freeze and resume it:
        to its links that is an autopilot gone silent and back)."""
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)

    def output(self) -> str:
        """What SITL printed (its console), for failure messages."""
        p = self.workdir / "sitl.out" if self.workdir else None
        return p.read_text(errors="replace") if p and p.exists() else ""

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the process group (SIGTERM, then SIGKILL); remove our temporary folder."""
        p, self.proc = self.proc, None
        if p is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGCONT)  # a frozen instance cannot act on SIGTERM
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        if self._own_dir and not self.keep_workdir and self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None
            self._own_dir = False

    def __enter__(self) -> SitlProcess:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

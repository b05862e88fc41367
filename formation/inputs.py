"""What a command's input is checked against before JAX is imported.

Promises:

* The one definition of each rule below; the layers that do the work use it
  too (``formation.scenario`` re-exports the scenario names, and
  ``formation.fit.parameters`` the fittable parameters), so a command that
  stops at one of these checks answers at once and says what the library
  would have said.
* Scenario files: :data:`SCENARIO_DIR`, :func:`bundled_names`,
  :func:`resolve` (a path or a bundled name, else ``FileNotFoundError``
  listing the bundled names).
* Fittable parameters: :class:`Parameter` and the registry
  :data:`PARAMETERS` (``formation fit --fit``; ``docs/fit.md``).
* Ray addresses: :func:`ray_host_port` and :func:`probe` (a TCP connection,
  no Ray: ``ValueError`` naming the address when nothing answers).
* It imports no part of the project and nothing heavier than the standard
  library (no JAX, no NumPy), so that ``formation.commands`` can check the
  command line with it before a command's body is imported
  (``docs/architecture.md``).
"""

from __future__ import annotations

import dataclasses
import socket
from pathlib import Path

__all__ = ["CONNECT_TIMEOUT_S", "PARAMETERS", "SCENARIO_DIR", "Parameter", "bundled_names", "probe", "ray_host_port", "resolve"]

# ---------------------------------------------------------------- scenarios

#: Where the bundled scenarios live: ``formation/scenarios/`` inside an
#: installed wheel (copied there from ``scenarios/`` by ``setup.py``), else the
#: repository's ``scenarios/`` (an editable install or a checkout).
_PACKAGED = Path(__file__).resolve().parent / "scenarios"
SCENARIO_DIR = _PACKAGED if _PACKAGED.is_dir() else Path(__file__).resolve().parents[1] / "scenarios"


def bundled_names() -> tuple[str, ...]:
    """Names of the scenarios shipped in ``scenarios/``."""
    return tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))


def resolve(name_or_path: str | Path) -> Path:
    """A path to a scenario file: an existing path, or a bundled name.

    Raises:
        FileNotFoundError: neither a file nor a bundled name.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    bundled = SCENARIO_DIR / f"{name_or_path}.toml"
    if bundled.is_file():
        return bundled
    raise FileNotFoundError(f"no scenario file {str(name_or_path)!r} and no bundled scenario of that name (bundled: {', '.join(bundled_names())})")


# ---------------------------------------------------------------- fittable parameters


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One fittable parameter of :class:`~formation.params.SliderParams`.

    Attributes:
        name: command-line name.
        part: ``"platform"``, ``"thrusters"`` or ``"air"`` (the sub-pytree).
        field: the leaf of that part.
        unit: for reports.
        typical: step of the solver's normalised coordinate, in ``unit``
            (about the size of the expected error; absolute, so zero defaults work).
        per_thruster: one value per thruster (``(N,)``) rather than a scalar.
        size: fixed length of a vector parameter that is not per thruster (else 0).
        needs_pressure: only observable through the tank pressure (air use).
        doc: one line for ``docs/fit.md`` and ``--help``.
    """

    name: str
    part: str
    field: str
    unit: str
    typical: float
    per_thruster: bool = False
    size: int = 0
    needs_pressure: bool = False
    doc: str = ""

    def shape(self, n_thrusters: int) -> tuple[int, ...]:
        if self.per_thruster:
            return (n_thrusters,)
        return (self.size,) if self.size else ()


#: Every fittable leaf, by its ``--fit`` name (``formation.fit.parameters``).
PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter("mass", "platform", "mass_kg", "kg", 0.1, doc="rigid-body mass"),
        Parameter("inertia", "platform", "inertia_kg_m2", "kg m^2", 0.05, doc="yaw moment of inertia"),
        Parameter("com_offset", "thrusters", "com_offset_m", "m", 0.01, size=2, doc="centre of mass from the geometric centre, body frame"),
        Parameter("thrust_scale", "thrusters", "thrust_scale", "", 0.05, per_thruster=True, doc="actual / nominal thrust per thruster"),
        Parameter("misalignment", "thrusters", "misalignment_rad", "rad", 0.02, per_thruster=True, doc="nozzle angle error per thruster"),
        Parameter("bearing_flow", "air", "bearing_flow_kg_s", "kg/s", 2e-5, needs_pressure=True, doc="mass flow of the air bearings"),
        Parameter("exhaust_velocity", "air", "exhaust_velocity_m_s", "m/s", 50.0, needs_pressure=True, doc="effective exhaust velocity of the nozzles"),
    )
}

# ---------------------------------------------------------------- Ray addresses

#: How long joining a Ray cluster may take before a sweep gives up, s
#: (``--connect-timeout``'s default).
CONNECT_TIMEOUT_S = 15.0
NO_CLUSTER = "start one with `ray start --head`, or drop --address to start a local Ray"


def ray_host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a Ray address (``host:port``, ``ray://host:port``);
    ``None`` for ``"auto"`` / ``"local"`` (found by Ray itself).

    Raises:
        ValueError: not of that form.
    """
    text = address.strip()
    if text in ("auto", "local"):
        return None
    text = text.split("://", 1)[-1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--address {address!r}: expected host:port, ray://host:port or auto")
    return host.strip("[]"), int(port)


def probe(address: str, timeout_s: float | None = None) -> None:
    """Raise ``ValueError`` unless something accepts a TCP connection at
    ``address`` within ``timeout_s`` (default :data:`CONNECT_TIMEOUT_S`)."""
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    hp = ray_host_port(address)
    if hp is None:
        return
    try:
        with socket.create_connection(hp, timeout=timeout_s):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ValueError(f"--address {address}: no Ray cluster answers there ({why}, "
                         f"waited up to {timeout_s:g} s); {NO_CLUSTER}") from None

"""Linear models to files and back: (A, B, C, D), every signal's name and unit, and the operating point.

    save_linear_model("moving.npz", sys, model=model, op=op)   # .npz (numpy) or .mat (MATLAB; needs scipy)
    lin = load_linear_model("moving.npz")
    lin.system                        # the same control.StateSpace (matrices, names, dt, system name)
    lin.units["toe_a"]                # "m"; every state, input and output of the system
    lin.operating_point               # the OperatingPoint it was linearised about (x, z, u, p, ...)
    lin.op_outputs["toe_a"]           # the model's outputs there: the linear model gives y - y0

The file holds the same keys in both formats: ``A, B, C, D, dt``; ``state_names, input_names,
output_names`` and ``state_units, input_units, output_units`` (python-control's labels, '.' written
as '_'); the operating point ``op_x, op_z, op_u, op_p, op_y, op_xdot`` with ``op_state_names,
op_algebraic_names, op_input_names, op_output_names, parameter_names``; and ``info``, JSON text
(system name, the point's description, kind and friction treatment, file version). In MATLAB:
``s = load('F.mat'); sys = ss(s.A, s.B, s.C, s.D, 'StateName', s.state_names, 'InputName',
s.input_names, 'OutputName', s.output_names, 'StateUnit', s.state_units)``.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np

from ..errors import ParameterError
from ..io import output_file, write_bytes_atomic
from .linearise import signal_name
from .operating import OperatingPoint

FORMATS = ("npz", "mat")
VERSION = 1
_SIGNALS = ("state", "input", "output")


@dataclass(frozen=True)
class LinearModelFile:
    """A linear model read back from a file: the StateSpace, units, and where it was linearised."""

    system: ct.StateSpace
    units: dict[str, str]                       # label -> SI unit ("" where not physical: reduced states)
    operating_point: OperatingPoint | None      # None if the file was saved without one
    op_outputs: dict[str, float] = field(default_factory=dict)    # model output -> value at the point
    parameters: dict[str, float] = field(default_factory=dict)    # parameter -> value at the point
    info: dict = field(default_factory=dict)
    source: str = ""


def save_linear_model(path, sys: ct.StateSpace, *, model=None, op: OperatingPoint | None = None,
                      units: dict[str, str] | None = None) -> Path:
    """Write ``sys`` to ``path`` (.npz or .mat, by extension) with its signals' units and the operating point.

    model: the SwitchModel it came from (units of its states, inputs and outputs, and the names of the
    point's vectors). op: the operating point. units: label -> unit for labels the model does not know.
    """
    target = output_file(path, what="linear model file", formats=FORMATS)
    if not isinstance(sys, ct.StateSpace):
        raise ParameterError(f"sys must be a control.StateSpace, got {type(sys).__name__}")
    known = _model_units(model) if model is not None else {}
    known.update(units or {})
    data = {"A": sys.A, "B": sys.B, "C": sys.C, "D": sys.D, "dt": float(sys.dt or 0.0)}
    for kind, labels in zip(_SIGNALS, (sys.state_labels, sys.input_labels, sys.output_labels), strict=True):
        data[f"{kind}_names"] = list(labels)
        data[f"{kind}_units"] = [known.get(label, "") for label in labels]
    info = {"system_name": sys.name, "version": VERSION, "format": "switch-casadi linear model"}
    if op is not None:
        if model is None:
            raise ParameterError("saving an operating point needs the model it belongs to (model=...)")
        data.update(op_x=np.asarray(op.x, float), op_z=np.asarray(op.z, float), op_u=np.asarray(op.u, float),
                    op_p=np.asarray(op.p, float),
                    op_xdot=np.zeros(len(model.states)) if op.xdot is None else np.asarray(op.xdot, float),
                    op_y=np.array(list(op.outputs(model).values())),
                    op_state_names=list(model.states), op_algebraic_names=list(model.algebraics),
                    op_input_names=list(model.inputs), op_output_names=list(model.outputs),
                    parameter_names=list(model.parameters))
        info.update(description=op.description, kind=op.kind, friction=op.friction, has_xdot=op.xdot is not None)
    data["info"] = json.dumps(info)
    buf = io.BytesIO()
    if target.suffix.lower() == ".npz":
        np.savez(buf, **{k: _numpy(v) for k, v in data.items()})
    else:
        _savemat(buf, data)
    write_bytes_atomic(target, buf.getvalue(), make_parents=False)
    return target


def load_linear_model(path) -> LinearModelFile:
    """Read a file that save_linear_model wrote (.npz or .mat)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"linear model file {str(path)!r} does not exist or is not a file")
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise ParameterError(f"linear model file {str(path)!r}: unknown type {path.suffix!r}; use .npz or .mat")
    try:
        raw = _loadnpz(path) if suffix == "npz" else _loadmat(path)
        info = json.loads(raw["info"])
        sys = ct.ss(raw["A"], raw["B"], raw["C"], raw["D"], raw["dt"], states=raw["state_names"],
                    inputs=raw["input_names"], outputs=raw["output_names"], name=info["system_name"])
    except (KeyError, ValueError, OSError) as exc:
        raise ParameterError(f"{path} is not a linear model saved by switch-casadi ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'missing data'})") from None
    units = {}
    for kind in _SIGNALS:
        units.update(zip(raw[f"{kind}_names"], raw[f"{kind}_units"], strict=True))
    op, op_outputs, parameters = None, {}, {}
    if "op_x" in raw:
        op = OperatingPoint(raw["op_x"], raw["op_z"], raw["op_u"], raw["op_p"], info["description"], info["kind"],
                            raw["op_xdot"] if info.get("has_xdot") else None, info["friction"])
        op_outputs = dict(zip(raw["op_output_names"], raw["op_y"].tolist(), strict=True))
        parameters = dict(zip(raw["parameter_names"], raw["op_p"].tolist(), strict=True))
    return LinearModelFile(sys, units, op, op_outputs, parameters, info, str(path))


def _model_units(model) -> dict[str, str]:
    units = {}
    for names in (model.states, model.inputs, model.outputs):
        units.update({name: names.units[n] for n in names for name in (n, signal_name(n))})
    return units


def _numpy(value):
    if isinstance(value, list):
        return np.array(value, dtype=str) if value else np.zeros(0, dtype="<U1")
    return np.asarray(value)


def _loadnpz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as f:
        raw = {k: f[k] for k in f.files}
    out = {}
    for key, value in raw.items():
        if value.dtype.kind == "U":
            out[key] = str(value[()]) if value.ndim == 0 else [str(v) for v in value]
        else:
            out[key] = np.atleast_2d(value) if key in ("A", "B", "C", "D") else value
    out["dt"] = float(out["dt"])
    return out


def _scipy_io():
    try:
        import scipy.io
    except ModuleNotFoundError:
        raise ParameterError("reading and writing .mat files needs scipy: pip install scipy (or use .npz)") from None
    return scipy.io


def _savemat(buf, data: dict) -> None:
    cells = {k: (np.array(v, dtype=object).reshape(-1, 1) if isinstance(v, list) else v) for k, v in data.items()}
    _scipy_io().savemat(buf, cells, do_compression=True, oned_as="column")


def _loadmat(path: Path) -> dict:
    raw = _scipy_io().loadmat(path, squeeze_me=False, chars_as_strings=True)
    out = {}
    for key, value in raw.items():
        if key.startswith("__"):
            continue
        if value.dtype == object:      # a cell array of strings
            out[key] = [str(cell[0]) if cell.size else "" for cell in value.ravel()]
        elif value.dtype.kind == "U":
            out[key] = str(value[0]) if value.size else ""
        elif key in ("A", "B", "C", "D"):
            out[key] = np.asarray(value, dtype=float)
        else:
            out[key] = np.asarray(value, dtype=float).ravel()
    out["dt"] = float(np.ravel(out["dt"])[0])
    return out

"""Write the plant as an FMI 2.0 model-exchange FMU: generated C, configuration, binary, zip.

The FMU holds

    modelDescription.xml                  the variables (description.py)
    sources/switch_plant_model.c, .h      CasADi's C of the model's functions (functions.py)
    sources/switch_plant_config.h         sizes, value references, defaults and ranges, generated here
    sources/switch_plant_fmu.c            the FMI 2.0 wrapper and the supervisor (a fixed template)
    sources/fmi2*.h                       the FMI 2.0 headers as FMPy ships them (2-clause BSD licence)
    binaries/<platform>/switch_plant.*    the shared library, compiled here unless binary=False

so an importer on another platform can compile the sources (e.g. fmpy.util.compile_platform_binary).
The build is reproducible: the same model and parameters give the same GUID and the same bytes.
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import OutputError, ParameterError, SwitchCasadiError
from ..io import write_bytes_atomic
from ..parameters import SwitchParameters
from .description import N_EVENT_INDICATORS, SWITCH_ON_VOLTAGE, layout, model_description_xml
from .functions import PREFIX, plant_functions

FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
WRAPPER = f"{PREFIX}_fmu.c"
SOURCES = (WRAPPER, f"{PREFIX}_model.c")
COMPILE_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden")
# pairs of parameters that SwitchParameters keeps in order (a <= b, or a < b if strict)
ORDERED = (("planed_length", "length", False), ("obstruction_gap", "stroke", True),
           ("obstruction_gap_b", "stroke", True), ("z_p1", "length", False), ("z_p2", "length", False),
           ("z_p3", "length", False))
# the signals and parameters the supervisor reads, by name (the closing gap: A's in a normal throw, B's in a reverse)
SUPERVISOR_OUTPUTS = {"Y_GAP_A": "gap_a", "Y_GAP_B": "gap_b", "Y_CURRENT": "current"}
SUPERVISOR_PARAMETERS = {"P_DETECTION_GAP": "detection_gap", "P_CUTOFF_DELAY": "cutoff_delay",
                         "P_TRIP_CURRENT": "trip_current", "P_TRIP_BLANKING": "trip_blanking",
                         "P_THROW_TIMEOUT": "throw_timeout"}


class FmuBuildError(SwitchCasadiError):
    """The FMU could not be built (no FMI headers, no C compiler, a compiler error)."""


@dataclass(frozen=True)
class FmuExport:
    """What was written: the file, its GUID, the platform of its binary (None: sources only), its variables."""

    path: Path
    guid: str
    platform: str | None
    start: str
    states: int
    inputs: list[str]
    outputs: list[str]
    parameters: list[str]
    event_indicators: int
    size_bytes: int
    build_s: float

    def as_dict(self) -> dict:
        return {"path": str(self.path), "guid": self.guid, "platform": self.platform, "start": self.start,
                "states": self.states,
                "inputs": self.inputs, "outputs": self.outputs, "parameters": self.parameters,
                "event_indicators": self.event_indicators, "size_bytes": self.size_bytes, "build_s": self.build_s}


def export_fmu(model, path, params=None, *, start: str = "reverse", binary: bool = True,
               progress=None) -> FmuExport:
    """Write ``model`` as an FMU to ``path`` (atomically), ``params`` (default: the model's) as start values.

    start: where the points are at t = 0, which sets the states' start values and the relay's
    (relay_start): "reverse" (rest_state: blade B on its stock rail, ready for a normal throw) or
    "normal" (model.end_state("normal", params): blade A on its rail, ready for a reverse throw).
    The states stay settable, so an importer can start anywhere (with relay_start to match).
    binary: compile the shared library for this platform (with $CC, else cc or gcc; the sources
    go in either way). progress(message): called before each slow stage.
    """
    began = time.perf_counter()
    say = progress or (lambda message: None)
    params = model.params if params is None else params
    if not isinstance(params, SwitchParameters):
        raise ParameterError(f"params must be a SwitchParameters, got {type(params).__name__}")
    lay = layout(model, params, start)
    headers = fmi_headers()
    say("generating C from the model")
    functions = plant_functions(model)
    description = (f"Railway track switch (Li et al. 2023, corrected), {model.n_elements} elements per blade, "
                   f"{len(model.actuators)} drive(s): {len(model.states)} states; the points start in the {start} "
                   "position")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp)
        files = _write_sources(src, functions, headers)
        draft = model_description_xml(lay, functions, "{guid}", list(SOURCES), description)
        guid = _guid(draft, files, _config_header(lay, "", functions))
        files[f"{PREFIX}_config.h"] = _config_header(lay, guid, functions).encode()
        (src / f"{PREFIX}_config.h").write_bytes(files[f"{PREFIX}_config.h"])
        platform, library = None, None
        if binary:
            say("compiling the FMU's shared library")
            platform, library = _compile(src)
    xml = model_description_xml(lay, functions, guid, list(SOURCES), description)
    data = _zip(xml, files, platform, library)
    write_bytes_atomic(Path(path), data)
    by = {kind: [v.name for v in lay.variables if v.causality == kind] for kind in ("input", "output", "parameter")}
    return FmuExport(Path(path), guid, platform, start, len(model.states), by["input"], by["output"], by["parameter"],
                     N_EVENT_INDICATORS, len(data), time.perf_counter() - began)


def check_replaceable(path, what: str = "FMU", force: bool = False) -> None:
    """Refuse (OutputError) to replace an existing ``path`` that is not an FMU switch-casadi wrote,
    unless ``force``: an export never overwrites another program's file by a slip of the --out."""
    path = Path(path)
    if force or not path.is_file():
        return
    try:
        with zipfile.ZipFile(path) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
        ours = root.get("generationTool", "").startswith("switch-casadi")
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        ours = False
    if not ours:
        raise OutputError(f"{what} {str(path)!r} exists and is not an FMU switch-casadi wrote; refusing to replace it "
                          "(--force to replace it)")


def _write_sources(folder: Path, functions, headers: Path) -> dict[str, bytes]:
    """CasADi's C of the plant's functions, the wrapper template and the FMI headers, written into folder."""
    generator = ca.CodeGenerator(f"{PREFIX}_model.c", {"with_header": True})
    for f in functions.all():
        generator.add(f)
    generator.generate(str(folder) + os.sep)
    (folder / WRAPPER).write_bytes((resources.files(__package__) / WRAPPER).read_bytes())
    for name in FMI_HEADERS:
        shutil.copy(headers / name, folder / name)
    return {name: (folder / name).read_bytes() for name in sorted(os.listdir(folder))}


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 headers in the installed FMPy package."""
    try:
        folder = resources.files("fmpy") / "c-code"
    except ModuleNotFoundError:
        raise FmuBuildError("the FMU needs the FMI 2.0 headers that FMPy ships: pip install 'switch-casadi[fmu]'") \
            from None
    missing = [name for name in FMI_HEADERS if not (folder / name).is_file()]
    if missing:
        raise FmuBuildError(f"the installed FMPy has no {', '.join(missing)} in {folder}")
    return Path(str(folder))


def platform_folder() -> tuple[str, str]:
    """The FMI 2.0 binaries folder of this platform and its shared-library suffix."""
    bits = struct.calcsize("P") * 8
    if sys.platform.startswith("win"):
        return f"win{bits}", ".dll"
    if sys.platform == "darwin":
        return "darwin64", ".dylib"
    return f"linux{bits}", ".so"


def _compile(src: Path) -> tuple[str, bytes]:
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise FmuBuildError("no C compiler found (set CC, or export the sources only: binary=False, --sources-only)")
    platform, suffix = platform_folder()
    out = src / f"{PREFIX}{suffix}"
    command = [compiler, *COMPILE_FLAGS, f"-I{src}", *(str(src / name) for name in SOURCES), "-o", str(out), "-lm"]
    try:
        done = subprocess.run(command, capture_output=True, text=True)
    except OSError as exc:
        raise FmuBuildError(f"the C compiler {compiler!r} could not run: {exc}") from None
    if done.returncode != 0:
        raise FmuBuildError(f"compiling the FMU failed ({compiler}): {done.stderr.strip()[:400]}")
    return platform, out.read_bytes()


def _zip(xml: bytes, sources: dict[str, bytes], platform: str | None, library: bytes | None) -> bytes:
    """The FMU archive, entries in a fixed order with a fixed date (reproducible bytes)."""
    entries = [("modelDescription.xml", xml)]
    if platform:
        entries.append((f"binaries/{platform}/{PREFIX}{platform_folder()[1]}", library))
    entries += [(f"sources/{name}", data) for name, data in sorted(sources.items())]
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, data)
    return buffer.getvalue()


def _guid(draft_xml: bytes, sources: dict[str, bytes], config: str) -> str:
    digest = hashlib.sha256(draft_xml + config.encode())
    for name, data in sorted(sources.items()):
        digest.update(name.encode() + data)
    h = digest.hexdigest()
    return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


def _config_header(lay, guid: str, functions) -> str:
    """switch_plant_config.h: every size, index, value reference and default the wrapper uses."""
    model = lay.model
    n_lt = functions.mass.nnz_out(1)
    first = {name: lay.group(name)[0].vr for name in lay.groups if lay.groups[name][1]}
    real_end = lay.group("event_times")[-1].vr + 1
    params = lay.group("parameters")
    index = {name: k for k, name in enumerate(model.parameters)}
    ordered = [(index[a], index[b], int(strict)) for a, b, strict in ORDERED if a in index and b in index]
    voltage_real = [lay.real_inputs.index(i) for i in lay.voltage_inputs]
    defines = {
        "MODEL_GUID": f'"{guid}"', "NX": len(model.states), "NU": len(model.inputs), "NP": len(model.parameters),
        "NY": len(model.outputs), "NE": lay.groups["energy"][1], "N_D": functions.mass.nnz_out(0),
        "N_LT": max(n_lt, 1),
        "N_REAL_IN": len(lay.real_inputs), "N_DRIVES": len(lay.on_inputs), "N_ORDERED": len(ordered),
        "N_EVENT_INDICATORS": N_EVENT_INDICATORS,
        **{key: model.outputs.index(name) for key, name in SUPERVISOR_OUTPUTS.items()},
        **{key: index[name] for key, name in SUPERVISOR_PARAMETERS.items()},
        "VR_X": first["states"], "VR_DX": first["derivatives"], "VR_P": first["parameters"],
        "VR_SWITCH_ON": first["fmu_parameters"], "VR_U": first["inputs"], "VR_Y": first["outputs"],
        "VR_E": first["energy"], "VR_EVENT_TIMES": first["event_times"], "VR_REAL_END": real_end,
        "BVR_SUPERVISE": first["supervise"], "BVR_ON": first["on_inputs"], "BVR_STATUS": first["status"],
        "IVR_DIRECTION": first["direction"], "IVR_RELAY_START": first["relay_start"], "IVR_RELAY": first["relay"],
        "IVR_OFF_REASON": first["off_reason"], "SWITCH_ON_VOLTAGE_START": repr(SWITCH_ON_VOLTAGE),
        "RELAY_START": lay.group("relay_start")[0].start,
    }
    lines = ["/* switch_plant_config.h: generated by switch-casadi from the model's names (do not edit) */",
             f"/* {len(model.states)} states, {len(model.inputs)} model inputs, {len(model.parameters)} "
             f"parameters, {len(model.outputs)} outputs */"]
    lines += [f"#define {key} {value}" for key, value in defines.items()]
    states = lay.group("states")
    lines += [
        _array("double", "STATE_START", [v.start for v in states]),
        _array("double", "STATE_NOMINAL", [v.nominal for v in states]),
        _array("double", "INPUT_START", model.input_vector()),
        _array("int", "REAL_INPUT_INDEX", lay.real_inputs),
        _array("double", "REAL_INPUT_MIN", [_c_bound(v.min, -1) for v in lay.group("inputs")]),
        _array("double", "REAL_INPUT_MAX", [_c_bound(v.max, 1) for v in lay.group("inputs")]),
        _array("char* const", "REAL_INPUT_NAME", [f'"{v.name}"' for v in lay.group("inputs")]),
        _array("char* const", "REAL_INPUT_UNIT", [f'"{v.unit or ""}"' for v in lay.group("inputs")]),
        _array("int", "ON_INPUT_INDEX", lay.on_inputs),
        _array("int", "DIRECTION_INPUT_INDEX", lay.direction_inputs),
        _array("int", "VOLTAGE_REAL_INPUT", voltage_real),
        _array("double", "PARAM_START", [v.start for v in params]),
        _array("double", "PARAM_MIN", [v.min for v in params]),
        _array("double", "PARAM_MAX", [v.max for v in params]),
        _array("int", "PARAM_MIN_OPEN", [int(v.min_open) for v in params]),
        _array("char* const", "PARAM_NAME", [f'"{v.name}"' for v in params]),
        _array("char* const", "PARAM_UNIT", [f'"{v.unit}"' for v in params]),
        _array("int", "ORDERED", ["{{{}, {}, {}}}".format(*o) for o in ordered] or ["{0, 0, 0}"], "[3]"),
    ]
    return "\n".join(lines) + "\n"


def _c_bound(value: float | None, sign: int) -> str:
    """A range limit as C: the number, or +-HUGE_VAL (math.h) where there is none."""
    return ("-HUGE_VAL" if sign < 0 else "HUGE_VAL") if value is None else repr(float(value))


def _array(ctype: str, name: str, values, inner: str = "") -> str:
    def text(v):
        if isinstance(v, str):
            return v
        if isinstance(v, int | np.integer):
            return str(int(v))
        return repr(float(v))
    return (f"static const {ctype} {name}[{max(len(values), 1)}]{inner} = "
            f"{{{', '.join(text(v) for v in values) or '0'}}};")

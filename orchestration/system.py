"""System descriptions: which components, how they connect, in which order they step.

A system is data (a TOML file or a dict), not code:

    name = "parafoil-ndi"
    coupling = "gauss-seidel"            # or "jacobi"
    order = ["wind", "controller", "parafoil"]

    [components]
    wind = "WindAtmosphere"              # instance name = model (FMU) name
    controller = "NDIController"
    parafoil = "Parafoil9DOF"

    connect_by_name = [["parafoil", "wind"], ...]   # every output of A feeds the input of B
                                                     # with the same name
    connections = [["controller.delta_a", "parafoil.delta_a"], ...]   # explicit ones

`resolve()` turns it into an explicit, validated list of (from, to) connections, which
is what the master steps and what the SSP export writes.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from ..models.components import Component, ParafoilComponent, WindComponent
from ..models.errors import ModelInputError
from .files import read_toml, resolve


SYSTEMS_DIR = Path(__file__).parent / "systems"
COUPLINGS = ("gauss-seidel", "jacobi")


def component_classes() -> dict[str, type[Component]]:
    """Model name -> component class (the direct backend's units, the FMUs' interfaces)."""
    classes = {ParafoilComponent.MODEL_NAME: ParafoilComponent, WindComponent.MODEL_NAME: WindComponent}
    try:
        from ..models.components import ControllerComponent
        classes[ControllerComponent.MODEL_NAME] = ControllerComponent
    except ImportError:  # pragma: no cover - during development of the controller component
        pass
    return classes


class SystemError_(ModelInputError):
    """A system description is not valid (names the key and the value)."""


@dataclass
class System:
    name: str
    components: dict[str, str]                      # instance -> model name
    order: list[str]
    coupling: str = "gauss-seidel"
    connections: list[tuple[str, str]] = field(default_factory=list)   # ("inst.var", "inst.var")
    initial_links: list[tuple[str, str]] = field(default_factory=list)  # ("a.param", "b.input")

    def variables(self, instance: str, causality: str) -> list[str]:
        cls = component_classes()[self.components[instance]]
        return [v.name for v in cls.VARIABLES if v.causality == causality]

    def var(self, instance: str, name: str):
        cls = component_classes()[self.components[instance]]
        for v in cls.VARIABLES:
            if v.name == name:
                return v
        raise SystemError_(f"system {self.name!r}: {self.components[instance]} instance {instance!r} "
                           f"has no variable {name!r}")

    def inputs_fed(self) -> set[str]:
        return {dst for _src, dst in self.connections}


def _split(ref: str, system_name: str, key: str) -> tuple[str, str]:
    if not isinstance(ref, str) or ref.count(".") < 1:
        raise SystemError_(f"system {system_name!r}: {key} entry {ref!r} is not 'instance.variable'")
    inst, var = ref.split(".", 1)
    return inst, var


def system_from_dict(doc: dict, source: str = "<dict>") -> System:
    name = str(doc.get("name", source))
    comps = doc.get("components")
    if not isinstance(comps, dict) or not comps:
        raise SystemError_(f"system {name!r}: 'components' must map instance names to model names")
    classes = component_classes()
    for inst, model in comps.items():
        if model not in classes:
            raise SystemError_(f"system {name!r}: component {inst!r} = {model!r} is not a known model; "
                               f"allowed: {', '.join(sorted(classes))}")
    order = doc.get("order", list(comps))
    if sorted(order) != sorted(comps):
        raise SystemError_(f"system {name!r}: 'order' = {order!r} must list each component once")
    coupling = doc.get("coupling", "gauss-seidel")
    if coupling not in COUPLINGS:
        raise SystemError_(f"system {name!r}: coupling = {coupling!r}; allowed: {', '.join(COUPLINGS)}")
    sys_ = System(name=name, components=dict(comps), order=list(order), coupling=coupling)
    conns: list[tuple[str, str]] = []
    for pair in doc.get("connect_by_name", []):
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in comps for p in pair)):
            raise SystemError_(f"system {name!r}: connect_by_name entry {pair!r} must be "
                               f"[source instance, destination instance]")
        src, dst = pair
        outs = set(sys_.variables(src, "output"))
        for v in sys_.variables(dst, "input"):
            if v in outs:
                conns.append((f"{src}.{v}", f"{dst}.{v}"))
    for pair in doc.get("connections", []):
        if not (isinstance(pair, list) and len(pair) == 2):
            raise SystemError_(f"system {name!r}: connection {pair!r} must be [\"a.out\", \"b.in\"]")
        conns.append((pair[0], pair[1]))
    seen: dict[str, str] = {}
    for src, dst in conns:
        si, sv = _split(src, name, "connection")
        di, dv = _split(dst, name, "connection")
        for inst in (si, di):
            if inst not in comps:
                raise SystemError_(f"system {name!r}: connection {src} -> {dst} names unknown instance {inst!r}")
        if sys_.var(si, sv).causality != "output":
            raise SystemError_(f"system {name!r}: connection source {src} is not an output")
        if sys_.var(di, dv).causality != "input":
            raise SystemError_(f"system {name!r}: connection destination {dst} is not an input")
        if dst in seen and seen[dst] != src:
            raise SystemError_(f"system {name!r}: input {dst} is fed twice ({seen[dst]} and {src})")
        seen[dst] = src
    sys_.connections = list(dict.fromkeys(conns))
    for pair in doc.get("initial_links", []):
        if not (isinstance(pair, list) and len(pair) == 2):
            raise SystemError_(f"system {name!r}: initial link {pair!r} must be [\"a.parameter\", \"b.input\"]")
        (si, sv), (di, dv) = _split(pair[0], name, "initial_links"), _split(pair[1], name, "initial_links")
        if si not in comps or di not in comps:
            raise SystemError_(f"system {name!r}: initial link {pair!r} names an unknown instance")
        if sys_.var(si, sv).causality != "parameter" or sys_.var(di, dv).causality != "input":
            raise SystemError_(f"system {name!r}: initial link {pair!r} must go from a parameter to an input")
        sys_.initial_links.append((pair[0], pair[1]))
    return sys_


def load_system(ref: str | Path | dict = "default") -> System:
    """A system by built-in name ('default'), file path, or dict."""
    if isinstance(ref, dict):
        return system_from_dict(ref)
    p = resolve(ref, SYSTEMS_DIR, "system", SystemError_)
    doc, _text = read_toml(p, "system", SystemError_)
    return system_from_dict(doc, p.stem)


# ----- SSP export ----------------------------------------------------------------------------

_SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def export_ssp(system: System, fmu_paths: dict[str, Path], out: Path,
               parameters: dict[str, dict[str, object]] | None = None) -> Path:
    """Write an SSP 1.0 archive: SystemStructure.ssd + resources/<Model>.fmu.

    Only component-to-component connections and inline parameter values are used, which
    is what SSP importers accept most widely.
    """
    ET.register_namespace("ssd", _SSD_NS)
    ET.register_namespace("ssc", _SSC_NS)
    ET.register_namespace("ssv", _SSV_NS)
    root = ET.Element(f"{{{_SSD_NS}}}SystemStructureDescription", version="1.0", name=system.name)
    sysel = ET.SubElement(root, f"{{{_SSD_NS}}}System", name=system.name)
    elems = ET.SubElement(sysel, f"{{{_SSD_NS}}}Elements")
    parameters = parameters or {}
    for inst in system.order:
        model = system.components[inst]
        comp = ET.SubElement(elems, f"{{{_SSD_NS}}}Component", name=inst,
                             type="application/x-fmu-sharedlibrary", source=f"resources/{model}.fmu")
        conns = ET.SubElement(comp, f"{{{_SSD_NS}}}Connectors")
        cls = component_classes()[model]
        for v in cls.VARIABLES:
            if v.causality not in ("input", "output", "parameter"):
                continue
            c = ET.SubElement(conns, f"{{{_SSD_NS}}}Connector", name=v.name, kind=v.causality)
            ET.SubElement(c, f"{{{_SSC_NS}}}{v.type}", **({"unit": v.unit} if v.type == "Real" and v.unit else {}))
        pv = parameters.get(inst)
        if pv:
            bindings = ET.SubElement(comp, f"{{{_SSD_NS}}}ParameterBindings")
            b = ET.SubElement(bindings, f"{{{_SSD_NS}}}ParameterBinding")
            values = ET.SubElement(b, f"{{{_SSD_NS}}}ParameterValues")
            pset = ET.SubElement(values, f"{{{_SSV_NS}}}ParameterSet", version="1.0", name=f"{inst}-parameters")
            params = ET.SubElement(pset, f"{{{_SSV_NS}}}Parameters")
            for name, value in pv.items():
                var = system.var(inst, name)
                p = ET.SubElement(params, f"{{{_SSV_NS}}}Parameter", name=name)
                if var.type == "Real":
                    ET.SubElement(p, f"{{{_SSV_NS}}}Real", value=repr(float(value)))
                elif var.type == "Integer":
                    ET.SubElement(p, f"{{{_SSV_NS}}}Integer", value=str(int(value)))
                elif var.type == "Boolean":
                    ET.SubElement(p, f"{{{_SSV_NS}}}Boolean", value="true" if value else "false")
                else:
                    ET.SubElement(p, f"{{{_SSV_NS}}}String", value=str(value))
    cel = ET.SubElement(sysel, f"{{{_SSD_NS}}}Connections")
    for src, dst in system.connections:
        si, sv = src.split(".", 1)
        di, dv = dst.split(".", 1)
        ET.SubElement(cel, f"{{{_SSD_NS}}}Connection", startElement=si, startConnector=sv,
                      endElement=di, endConnector=dv)
    ET.SubElement(root, f"{{{_SSD_NS}}}DefaultExperiment", startTime="0.0", stopTime="150.0")
    xml = ET.tostring(root, encoding="unicode", xml_declaration=False)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", '<?xml version="1.0" encoding="UTF-8"?>\n' + xml)
        for model in sorted(set(system.components.values())):
            z.write(fmu_paths[model], f"resources/{model}.fmu")
    return out


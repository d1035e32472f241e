"""The XML a plant FMU carries, written from its model.toml table: modelDescription.xml for
FMI 2.0 (scalar variables) and for FMI 3.0 (array variables), and the FMI 3.0
sources/buildDescription.xml.  Both versions declare the same model: Co-Simulation and Model
Exchange, saved states, state nominals, and outputs that depend on states only."""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from plant_fmu.variables import ModelTable, Variable

GENERATION_TOOL = "plant_fmu/build.py"
LOG_CATEGORIES = [
    '  <LogCategories>',
    '    <Category name="logStatusError" description="errors: bad input, bad parameters, solver failure"/>',
    '    <Category name="logStatusWarning" description="warnings"/>',
    '  </LogCategories>',
    '  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>',
]
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Enumeration", "Boolean": "Boolean"}


def _units(table: ModelTable) -> list[str]:
    units = sorted({v.unit for v in table.variables if v.unit})
    return ["  <UnitDefinitions>", *[f"    <Unit name={quoteattr(u)}/>" for u in units], "  </UnitDefinitions>"]


def _type_definitions(table: ModelTable, open_tag: str, close_tag: str) -> list[str]:
    """<TypeDefinitions> of the model's enumerations (none without any), each type opened by
    ``open_tag`` (its name in {}) and closed by ``close_tag``: FMI 2.0 and 3.0 spell them apart."""
    if not table.enums:
        return []
    out = ["  <TypeDefinitions>"]
    for enum, items in table.enums.items():
        out.append("    " + open_tag.format(enum))
        out += [f'      <Item name="{item}" value="{i + 1}"/>' for i, item in enumerate(items)]
        out.append("    " + close_tag)
    return out + ["  </TypeDefinitions>"]


def _calculated(v: Variable) -> bool:
    return v.section in ("state", "output", "local")


def _start(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return repr(float(v.start)) if v.type == "Real" else str(int(v.start))


def _derivatives(table: ModelTable) -> list[Variable]:
    """The state derivatives in the order of the states: that order is the state vector's
    (fmi2GetContinuousStates, fmi3GetContinuousStates) for every importer."""
    of = {v.derivative_of: v for v in table.variables if v.derivative_of}
    return [of[s.name] for s in table.states()]


def _initial_unknowns(table: ModelTable) -> list[Variable]:
    """Outputs, states and derivatives: all computed when initialization ends."""
    return [v for v in table.variables if v.causality == "output" or v.section == "state" or v.derivative_of]


# ---- FMI 2.0 ----


def model_description2(table: ModelTable, sources: list[str]) -> str:
    """FMI 2.0 modelDescription.xml: every array element a ScalarVariable; ``sources`` the C
    files in sources/ that build the binary."""
    name = table.name
    files = ["    <SourceFiles>", *[f'      <File name="{s}"/>' for s in sources], "    </SourceFiles>"]
    capabilities = 'canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"'
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{table.guid}"',
        f"  description={quoteattr(table.description)} generationTool=\"{GENERATION_TOOL}\"",
        '  variableNamingConvention="structured" numberOfEventIndicators="0">',
        f'  <ModelExchange modelIdentifier="{name}" {capabilities}>', *files, "  </ModelExchange>",
        f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true" {capabilities}>',
        *files, "  </CoSimulation>",
        *_units(table),
    ]
    out += _type_definitions(table, '<SimpleType name="{}"><Enumeration>', "</Enumeration></SimpleType>")
    out += [*LOG_CATEGORIES, "  <ModelVariables>"]
    state_index = {v.name: v.index for v in table.states()}
    for v in table.variables:
        attrs = f'name="{v.name}" valueReference="{v.vr}" causality="{v.causality}" variability="{v.variability}"'
        if _calculated(v):
            attrs += ' initial="calculated"'
        out.append(f"    <ScalarVariable {attrs} description={quoteattr(v.description)}>")
        inner = []
        if v.type == "Real":
            if v.unit:
                inner.append(f'unit="{v.unit}"')
            if v.section == "state" and v.nominal != 1.0:
                inner.append(f'nominal="{v.nominal!r}"')
            if v.derivative_of:
                inner.append(f'derivative="{state_index[v.derivative_of]}"')
        elif v.type == "Enumeration":
            inner.append(f'declaredType="{v.enum}"')
        if not _calculated(v):
            inner.append(f'start="{_start(v)}"')
        out.append(f"      <{v.type} {' '.join(inner)}/>")
        out.append("    </ScalarVariable>")
    outputs = [v for v in table.variables if v.causality == "output"]
    out += [
        "  </ModelVariables>",
        "  <ModelStructure>",
        "    <Outputs>",
        *[f'      <Unknown index="{v.index}" dependencies="{" ".join(str(k.index) for k in table.dependencies(v))}"/>'
          for v in outputs],
        "    </Outputs>",
        "    <Derivatives>",
        *[f'      <Unknown index="{v.index}"/>' for v in _derivatives(table)],
        "    </Derivatives>",
        "    <InitialUnknowns>",
        *[f'      <Unknown index="{v.index}"/>' for v in _initial_unknowns(table)],
        "    </InitialUnknowns>",
        "  </ModelStructure>",
        "</fmiModelDescription>",
        "",
    ]
    return "\n".join(out)


# ---- FMI 3.0 ----


def value_references3(table: ModelTable) -> dict[str, int]:
    """FMI 3.0 value reference of each array (or scalar) by name; 0 is the time."""
    return {"time": 0} | {elements[0].base: i + 1 for i, elements in enumerate(table.arrays())}


def model_description3(table: ModelTable) -> str:
    """FMI 3.0 modelDescription.xml: arrays as array variables (e.g. valve_voltage[6])."""
    name = table.name
    vr3 = value_references3(table)
    capabilities = 'canGetAndSetFMUState="true" canSerializeFMUState="true"'
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{table.guid}"',
        f"  description={quoteattr(table.description)} generationTool=\"{GENERATION_TOOL}\">",
        f'  <ModelExchange modelIdentifier="{name}" {capabilities}/>',
        f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true" {capabilities}/>',
        *_units(table),
    ]
    out += _type_definitions(table, '<EnumerationType name="{}">', "</EnumerationType>")
    out += [
        *LOG_CATEGORIES,
        "  <ModelVariables>",
        '    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"'
        ' description="simulated time"/>',
    ]
    for elements in table.arrays():
        v = elements[0]
        attrs = [f'name="{v.base}"', f'valueReference="{vr3[v.base]}"', f"description={quoteattr(v.description)}",
                 f'causality="{v.causality}"', f'variability="{v.variability}"']
        if _calculated(v):
            attrs.append('initial="calculated"')
        if v.type == "Enumeration":
            attrs.append(f'declaredType="{v.enum}"')
        if v.unit:
            attrs.append(f'unit="{v.unit}"')
        if v.section == "state" and v.nominal != 1.0:
            attrs.append(f'nominal="{v.nominal!r}"')
        if v.derivative_of:
            attrs.append(f'derivative="{vr3[table.by_name(v.derivative_of).base]}"')
        if not _calculated(v):
            attrs.append(f'start="{" ".join(_start(e) for e in elements)}"')
        element = f"    <{FMI3_TYPES[v.type]} {' '.join(attrs)}"
        out.append(element + (f'>\n      <Dimension start="{v.size}"/>\n    </{FMI3_TYPES[v.type]}>'
                              if v.size else "/>"))
    first = [elements[0] for elements in table.arrays()]
    out += ["  </ModelVariables>", "  <ModelStructure>"]
    for v in first:
        if v.causality == "output":
            knowns = sorted({vr3[k.base] for e in table.arrays()[first.index(v)] for k in table.dependencies(e)})
            out.append(f'    <Output valueReference="{vr3[v.base]}" dependencies="{" ".join(map(str, knowns))}"/>')
    out += [f'    <ContinuousStateDerivative valueReference="{vr3[v.base]}"/>'
            for v in _derivatives(table) if v.element == 0]
    initial = {v.base for v in _initial_unknowns(table)}
    out += [f'    <InitialUnknown valueReference="{vr3[v.base]}"/>' for v in first if v.base in initial]
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def build_description3(table: ModelTable, sources: list[str]) -> str:
    """FMI 3.0 sources/buildDescription.xml: the C99 files that build the binary, with libm."""
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier="{table.name}">',
        '    <SourceFileSet language="C99">',
        *[f'      <SourceFile name="{s}"/>' for s in sources],
        "    </SourceFileSet>",
        '    <Library name="m" description="the C math library (libm)"/>',
        "  </BuildConfiguration>",
        "</fmiBuildDescription>",
        "",
    ])

"""The README's generated parts and commands stay true."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_readme_interface_tables_are_generated_from_the_components():
    spec = importlib.util.spec_from_file_location("interface_table", ROOT / "tools" / "interface_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- interface-table:begin -->\n(.*)<!-- interface-table:end -->", text, re.S)
    assert m, "README has no interface-table section"
    assert m.group(1) == mod.section(), "README interface tables are stale: run tools/interface_table.py"


def test_readme_quick_start_has_exactly_two_commands_that_ci_runs():
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)\n```", quick, re.S)
    assert len(blocks) == 2 and all("\n" not in b for b in blocks)
    assert "parafoil-cosim run" in blocks[0]
    test_cmd = blocks[1].split("&& ", 3)[-1]
    assert test_cmd in (ROOT / ".ci" / "run").read_text()


def _figures():
    spec = importlib.util.spec_from_file_location("readme_figures", ROOT / "tools" / "readme_figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _section(name):
    m = re.search(rf"<!-- figures:{name}:begin -->\n(.*?)<!-- figures:{name}:end -->", (ROOT / "README.md").read_text(),
                  re.S)
    assert m, f"README has no figures:{name} section"
    return m.group(1)


@pytest.mark.parametrize("name", ["vehicle", "scenarios", "joint", "rk4",
                                  pytest.param("bifurcation", marks=pytest.mark.slow)])
def test_readme_figures_are_the_models(name):
    assert _section(name) == _figures().SECTIONS[name](), f"README figures:{name} is stale: run tools/readme_figures.py --write"


def test_every_built_in_scenario_is_in_the_readme_table():
    from parafoil_cosim.orchestration.scenarios import builtin_scenarios
    table = _section("scenarios")
    missing = [n for n in builtin_scenarios() if f"`{n}`" not in table]
    assert not missing, f"add {missing} to scenarios() in tools/readme_figures.py and run it with --write"


@pytest.mark.slow
def test_readme_linear_figures_are_the_analysis():
    assert _section("linear") == _figures().linear(), "README figures:linear is stale: run tools/readme_figures.py --write"


@pytest.mark.slow
def test_readme_fmu_linear_figures_are_the_analysis():
    assert _section("fmu_linear") == _figures().fmu_linear(), \
        "README figures:fmu_linear is stale: run tools/readme_figures.py --write fmu_linear"


@pytest.mark.slow
def test_the_scenarios_settle_in_the_trims_the_readme_gives():
    """The scenario table's figures are the trims of the scenarios' controls: flown (direct
    backend), the scenarios end in those trims at the density of their height."""
    import dataclasses
    import math

    from parafoil_cosim.models.trim import trim
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario

    mu = math.radians(9.0)
    cases = {"glide": [(0.0, 0.0)], "full-brake": [(0.0, 1.0)], "turn-right": [(0.24, 0.0)],
             "turn-left": [(-0.24, 0.0)], "turn-sweep": [(0.05, 0.0), (0.12, 0.0), (0.24, 0.0)]}
    for name, controls in cases.items():
        spec = load_scenario(name)
        for variant, (da, ds) in zip(spec.runs(), controls):
            res = run(dataclasses.replace(variant, backend="direct"))
            tail = res.time >= res.time[-1] - 5.0
            t = trim(da, ds, mu=mu, rho=float(res["wind.rho"][tail].mean()))
            for column, expected, tol in (("parafoil.alpha_p", t.alpha_p, math.radians(0.1)),
                                          ("parafoil.gamma", t.gamma, math.radians(0.1)),
                                          ("parafoil.r_p", t.r_p, math.radians(0.05))):
                got = float(res[column][tail].mean())
                assert abs(got - expected) < tol, (name, variant.variant, column, math.degrees(got),
                                                   math.degrees(expected))

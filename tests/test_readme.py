"""The README's generated parts and commands stay true."""

import importlib.util
import re
from pathlib import Path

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

"""servo_driver stands alone: it must not import companion (architecture section 5)."""

import ast
import pathlib

import servo_driver

ROOT = pathlib.Path(servo_driver.__file__).parent


def test_no_module_imports_companion():
    offenders = []
    for path in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in
                          ("companion", "sim")]
    assert not offenders
    assert len(list(ROOT.rglob("*.py"))) > 10  # the scan really saw the package

"""docs/architecture.md's import rules hold over adelta/ (every import,
top-level or inside a function)."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"


def _tables():
    rules, exceptions = {}, {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or set(line) <= set("|-: ") or cells[0] in ("package", "module"):
            continue
        if len(cells) == 2:
            rules[cells[0]] = {c.strip() for c in cells[1].split(",") if c.strip()}
        elif len(cells) == 3:
            exceptions[cells[0]] = {c.strip() for c in cells[1].split(",") if c.strip()}
    return rules, exceptions


def _imports():
    """(importing module, its package, imported package, file:line) for every
    import of another adelta package."""
    for path in sorted((ROOT / "adelta").rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        package = module.split(".")[1] if "." in module else "adelta"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name.startswith("adelta."):
                    target = name.split(".")[1]
                    if target != package:
                        yield module, package, target, f"{rel}.py:{node.lineno}"


def test_the_rules_cover_every_package_and_form_layers():
    rules, _ = _tables()
    packages = {p.name for p in (ROOT / "adelta").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    packages |= {p.stem for p in (ROOT / "adelta").glob("*.py") if p.stem != "__init__"}
    assert packages | {"adelta"} == set(rules)
    order = list(rules)
    for package, allowed in rules.items():
        # each package imports only packages listed before it: no cycles
        assert all(order.index(a) < order.index(package) for a in allowed), package


def test_every_import_in_adelta_follows_docs_architecture():
    rules, exceptions = _tables()
    bad = [f"{where}: {module} imports adelta.{target}"
           for module, package, target, where in _imports()
           if target not in rules[package] and target not in exceptions.get(module, set())]
    assert not bad, "imports against docs/architecture.md:\n" + "\n".join(bad)


def test_the_check_sees_function_level_imports():
    found = {(m, t) for m, _, t, _ in _imports()}
    assert ("adelta.translate.glsl_import", "api") in found  # imported inside import_glsl
    assert re.search(r"\| adelta\.translate\.glsl_import \| api \|", DOC.read_text())


MAX_MODULE_LINES = 800  # docs/architecture.md: a module is one idea


def test_no_module_is_over_800_lines():
    long = [f"{p.relative_to(ROOT)}: {n} lines" for p in sorted((ROOT / "adelta").rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, "split these modules:\n" + "\n".join(long)

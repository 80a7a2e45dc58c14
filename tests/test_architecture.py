"""The map in docs/architecture.md stays true: every service module and router is in it, and every name it gives
in backticks is still defined in the code (it once named `Costmaps.get` and `check_observation`, long gone)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = (ROOT / "docs" / "architecture.md").read_text()
SOURCES = {p: p.read_text() for d in ("sim", "models", "service", "clients", "shapes", "deploy")
           for p in (ROOT / d).rglob("*.py")}
FILE_SUFFIXES = ("py", "md", "toml", "sql", "json", "npz", "safetensors", "png", "csv", "yml", "cfg", "http")


def defines(source: str, name: str) -> bool:
    return re.search(rf"^\s*(?:async\s+)?(?:def|class)\s+{re.escape(name)}\b|^\s*{re.escape(name)}\s*[:=]"
                     rf"|\bself\.{re.escape(name)}\s*[:=]", source, re.M) is not None


def test_every_service_module_and_router_is_on_the_map() -> None:
    modules = [p for p in sorted((ROOT / "service").glob("*.py")) if p.name != "__init__.py"]
    missing = [p.name for p in modules if f"`{p.name}`" not in DOC and f"{p.name}`" not in DOC]
    assert missing == [], f"docs/architecture.md does not place {missing}"
    routers_row = next(line for line in DOC.splitlines() if line.startswith("| `routers/`"))
    routers = [p.stem for p in sorted((ROOT / "service" / "routers").glob("*.py")) if p.name != "__init__.py"]
    assert [r for r in routers if f"`{r}`" not in routers_row] == []


def test_every_name_on_the_map_is_defined_in_the_code() -> None:
    names = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)`", DOC))
    stale = []
    for name in sorted(names):
        parts = name.split(".")
        if name.isupper() or name.startswith("DRP_") or parts[-1] in FILE_SUFFIXES or len(parts) > 2:
            continue  # settings, file names, module paths
        if len(parts) == 2 and parts[0][:1].isupper():  # Class.member: the member is in the class's body
            bodies = [m[0] for s in SOURCES.values()
                      for m in re.finditer(rf"^class {parts[0]}\b.*?(?=^\S|\Z)", s, re.M | re.S)]
            if not any(defines(b, parts[1]) for b in bodies):
                stale.append(name)
        elif len(parts) == 1 and not any(defines(s, name) or f"/{name}.py" in str(p) or p.parent.name == name
                                         for p, s in SOURCES.items()):
            stale.append(name)
    assert stale == [], f"docs/architecture.md names what the code no longer defines: {stale}"

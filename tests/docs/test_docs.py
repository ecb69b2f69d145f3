"""The documentation site builds, documents every public name, and the tree cites nothing outside it."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"

# A tracked file must not point outside the repository: machine paths, or design notes that
# live beside it (their content is in docs/algorithm.md). Written in pieces so that this file
# does not match itself.
FORBIDDEN = ["/wo" + "rk/", "ALGORITHM" + ".md", "NUMERICS" + ".md", "../sh" + "ared"]


def _public_names():
    """Public names of `jaxstrain`: `__all__` if it has one, else every public attribute.

    Attributes that are subpackages (the pipeline stages) are not public API; public modules
    (`jaxstrain.shapes`, `jaxstrain.plot`) are plain modules and are kept.
    """
    import jaxstrain

    if hasattr(jaxstrain, "__all__"):
        return sorted(jaxstrain.__all__)
    names = []
    for name in dir(jaxstrain):  # includes the lazily imported names (`__dir__`)
        if name.startswith("_"):
            continue
        value = getattr(jaxstrain, name)
        if isinstance(value, type(jaxstrain)) and hasattr(value, "__path__"):
            continue  # a subpackage
        names.append(name)
    return sorted(names)


def _api_entries():
    """Names `X` of every `::: jaxstrain.X` line in the docs pages."""
    entries = set()
    for page in DOCS.glob("*.md"):
        for match in re.finditer(r"^:::\s+jaxstrain\.([\w.]+)\s*$", page.read_text(), re.M):
            entries.add(match.group(1))
    return entries


def test_mkdocs_build_strict(tmp_path):
    """`mkdocs build --strict` passes: every page, link, anchor and API entry resolves."""
    pytest.importorskip("mkdocs", reason="mkdocs is not installed: pip install -e '.[docs]'")
    pytest.importorskip(
        "material", reason="mkdocs-material is not installed: pip install -e '.[docs]'"
    )
    pytest.importorskip(
        "mkdocstrings", reason="mkdocstrings is not installed: pip install -e '.[docs]'"
    )
    # the notebooks are built as stored: tests/test_notebooks.py runs them (CI's build executes them)
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", JAXSTRAIN_DOCS_EXECUTE="false")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, (
        f"mkdocs build --strict failed (exit {proc.returncode}):\n"
        f"{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}"
    )
    assert (tmp_path / "site" / "index.html").is_file()


def test_every_public_name_has_an_api_entry():
    """Each public name of `jaxstrain` has a `::: jaxstrain.NAME` entry on some docs page."""
    missing = sorted(set(_public_names()) - _api_entries())
    assert not missing, (
        f"public names without an API entry: {missing}; add `::: jaxstrain.NAME` to the "
        "matching docs/api-*.md page"
    )


def test_api_entries_are_public_names():
    """Every `::: jaxstrain.X` entry names something public (a renamed or removed name is caught)."""
    import jaxstrain

    stale = sorted(
        entry
        for entry in _api_entries()
        if entry.split(".")[0].startswith("_") or not hasattr(jaxstrain, entry.split(".")[0])
    )
    assert not stale, f"API entries that are not public names of jaxstrain: {stale}"


def test_public_names_do_not_shadow_submodules():
    """No public function or class has the name of a submodule of `jaxstrain`.

    The docs read the package statically (griffe), which resolves `jaxstrain.NAME` to the
    submodule when both exist, so the API page would document the module, not the object.
    """
    import jaxstrain

    clashes = []
    for name in _public_names():
        if isinstance(getattr(jaxstrain, name), type(jaxstrain)):
            continue  # a public module (shapes, plot): that is what the entry should show
        if importlib.util.find_spec(f"jaxstrain.{name}") is not None:
            clashes.append(name)
    assert not clashes, f"public names that are also submodules of jaxstrain: {clashes}"


def _tracked_files():
    try:
        proc = subprocess.run(
            ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, timeout=60, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as error:
        pytest.skip(f"git is not available: {error}")
    if proc.returncode != 0:
        pytest.skip("not a git checkout: cannot list the tracked files")
    return [REPO / name for name in proc.stdout.decode().split("\0") if name]


def test_no_tracked_file_cites_outside_the_repository():
    """No tracked text file names a machine path or a design note that lives outside the repo."""
    this = Path(__file__).resolve()
    hits = []
    for path in _tracked_files():
        if path.resolve() == this or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary (figures, meshes stored as binary)
        text = data.decode("utf-8", errors="replace")
        for pattern in FORBIDDEN:
            for lineno, line in enumerate(text.splitlines(), 1):
                if pattern in line:
                    hits.append(f"{path.relative_to(REPO)}:{lineno}: {pattern!r}")
    assert not hits, "tracked files cite paths outside the repository:\n" + "\n".join(hits)


def test_code_blocks_do_not_scroll_sideways():
    """No line of a fenced code block in the docs pages is longer than 88 characters (long
    trailing comments go on their own line above the code)."""
    long = []
    for page in sorted(DOCS.glob("*.md")):
        inside = False
        for lineno, line in enumerate(page.read_text().splitlines(), 1):
            if line.lstrip().startswith("```"):
                inside = not inside
            elif inside and len(line) > 88:
                long.append(f"{page.name}:{lineno}: {len(line)} characters")
    assert not long, long


def test_readme_says_which_notebooks_run_in_the_default_tests():
    """The README names the notebooks that the default `pytest` runs: those not in SLOW_CASES."""
    from tests.conftest import SLOW_CASES

    names = {p.stem for p in (REPO / "notebooks").glob("*.ipynb")}
    slow = {n for n in names if f"test_notebooks.py::test_notebook_runs[{n}.ipynb]" in SLOW_CASES}
    text = (REPO / "README.md").read_text()
    said = set(re.findall(r"`(\w+)` in the default `pytest`", text))
    assert names - slow, "at least one notebook runs in the default set"
    assert said == names - slow, (said, names - slow)

"""Numbers the docs quote from a script come from a file the script writes, and a fresh run
reproduces them.

`examples/similarity_heart.py --numbers docs/generated/similarity_heart.md` writes the
similarity counts (entries accepted, result codes) and the largest distances; the docs pages
include that file (pymdownx.snippets) instead of quoting the numbers themselves.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"
SNIPPET = "generated/similarity_heart.md"
PAGES = ["similarity.md", "relaxation.md"]
INCLUDE = re.compile(r'^--8<--\s+"' + re.escape(SNIPPET) + '"\\s*$', re.M)
# an entry count written out in prose ("26 of the 30 heart entries", "26 of 30 entries")
COUNT = re.compile(r"\b\d+ of (?:the )?\d+ (?:[a-z-]+ ){0,2}entries\b")


def _example():
    spec = importlib.util.spec_from_file_location(
        "similarity_heart", REPO / "examples" / "similarity_heart.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tokens(text: str):
    """The numbers of the generated list, in order (HTML comments dropped): integers (counts,
    frame labels) as str, decimals as float."""
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    out = []
    for tok in re.findall(r"\d+(?:\.\d+)?(?:e-?\d+)?", text):
        out.append(float(tok) if ("." in tok or "e" in tok) else tok)
    return out


@pytest.mark.parametrize("page", PAGES)
def test_pages_include_the_generated_numbers(page):
    assert INCLUDE.search((DOCS / page).read_text()), f"docs/{page} does not include {SNIPPET}"


def test_no_page_quotes_entry_counts_of_its_own():
    pages = [*sorted(DOCS.glob("*.md")), REPO / "README.md"]
    stale = {p.name: COUNT.findall(p.read_text()) for p in pages}
    stale = {k: v for k, v in stale.items() if v}
    assert not stale, f"entry counts quoted by hand (include {SNIPPET} instead): {stale}"


def test_generated_file_is_what_the_example_writes_from_its_counts():
    """The committed file parses as the example's format (the same function formats it)."""
    text = (DOCS / SNIPPET).read_text()
    heart = re.search(r"Heart, (\d+) frames .*?\*\*(\d+) of (\d+)\*\* entries accepted", text)
    assert heart, text
    frames, accepted, entries = (int(x) for x in heart.groups())
    assert entries == frames * (frames - 1)  # symmetric matrix, off-diagonal entries
    assert 0 < accepted <= entries
    shipped = list((REPO / "jaxstrain" / "data" / "heart-bivme").glob("patient1_LV_ENDOCARDIAL_*"))
    assert frames == len(shipped), "frames shipped changed: regenerate " + SNIPPET


# Result counts are not bit-reproducible across CPUs: where the energy wanders, whether a pair
# converges (3 iterations within tolerance) or stagnates depends on the order of a floating-point
# reduction (the example gave 102 of 462 entries converged here; other batchings and inputs
# perturbed at float32 rounding 106, 114 and 118). Before that rule and the 500-iteration
# default, CI's 2-core machine gave 406 accepted and 236 converged where this one gave 398 and
# 220, pairs ending either side of 100 iterations. Counts agree to 5% of the entries;
# the distances, frame labels and entry totals agree exactly or to their printed digits.
COUNT_TOLERANCE = 0.05
RESULT_COUNT = re.compile(r"(\d+)(?= converged| stagnated| with result)|\*\*(\d+)(?= of )")


def _counts(text: str):
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    return [int(a or b) for a, b in RESULT_COUNT.findall(text)], RESULT_COUNT.sub("#", text)


@pytest.mark.slow  # about 40 s on 2 cores
def test_a_fresh_run_of_the_example_reproduces_the_generated_numbers(tmp_path):
    example = _example()
    fresh = tmp_path / "numbers.md"
    example.main(str(tmp_path / "figure.png"), numbers=str(fresh))
    committed_counts, committed_rest = _counts((DOCS / SNIPPET).read_text())
    new_counts, new_rest = _counts(fresh.read_text())
    why = f"regenerate docs/{SNIPPET}: fresh run\n{fresh.read_text()}\ncommitted\n" + (
        DOCS / SNIPPET
    ).read_text()
    committed, new = _tokens(committed_rest), _tokens(new_rest)
    assert len(new) == len(committed) and len(new_counts) == len(committed_counts), why
    entries = [int(x) for x in re.findall(r"of (\d+)\*\*", fresh.read_text())]
    assert len(entries) == 2, why
    # the heart's counts come first, then the tubes'
    n_heart = len(RESULT_COUNT.findall(fresh.read_text().splitlines()[1]))
    for k, (a, b) in enumerate(zip(new_counts, committed_counts, strict=True)):
        total = entries[0] if k < n_heart else entries[1]
        assert abs(a - b) <= max(1, COUNT_TOLERANCE * total), why
    for a, b in zip(new, committed, strict=True):
        if isinstance(b, float):  # distances, written to 2 significant digits
            assert a == pytest.approx(b, rel=0.06, abs=1e-4), (fresh.read_text(), b)
        else:  # entry totals and frame labels: exact
            assert a == b, why


def test_count_tolerance_reads_the_counts_it_compares():
    counts, rest = _counts((DOCS / SNIPPET).read_text())
    heart = re.search(r"\*\*(\d+) of", (DOCS / SNIPPET).read_text())
    assert counts[0] == int(heart.group(1)) and len(counts) >= 6
    assert "converged" in rest and "# converged" in rest

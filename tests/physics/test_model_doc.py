"""Every equation tag the package cites resolves in docs/model.md.

The code cites the model document by its tags: displayed equations "(P13)", "P46-P49",
"P9, P10, P39"; sections "§4.2", "§2-§8", "§4.3-4.6"; ambiguity notes "(P4, A1)",
"docs/model.md A15". This test reads the comments and string literals (docstrings included)
of every ``.py`` file under ``wingbo/`` and checks that

* each P number is the tag of a displayed equation of docs/model.md (``\\tag{...}``),
* each § number is a section heading of docs/model.md (``## §4 ...``, ``### §4.2 ...``),
* each A number is a row of the ambiguity table of docs/model.md §11,

and that no file under ``wingbo/`` still names the absent specification file. Ranges count
every number in them. Code tokens (identifiers, numbers, hex literals) are never read, and
"P*" (the objective), "P_m", "HTTP2" or "A100" are not tags. A § reference right after the
name of another Markdown document (e.g. "CAND_BASELINE.md §3") is that document's, not ours.
"""

from __future__ import annotations

import pytest
import io
import re
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "wingbo"
DOC = ROOT / "docs" / "model.md"
SPEC_FILE_NAME = "UBET_" + "SPEC"  # split so that this file does not match its own search

# ---- tag grammar -----------------------------------------------------------------------
_DASH = r"\s*(?:-|–|—|\.\.)\s*"
# P13, P46-P49, P46-49, P34–P36, (P17)-(P20); 1-2 digits, not inside a word ("HTTP2", "0x1P3",
# "P2P"); a range's second end needs its "P" unless the dash touches both numbers ("(P39) - 1"
# is no range)
_P_TAG = re.compile(r"(?<![\w\\])\(?P(\d{1,2})\)?(?:" + _DASH + r"\(?P(\d{1,2})\)?|[-–](\d{1,2}))?(?![\w])")
# §4, §4.2, §2-§8, §4.1-4.2 (the same rule for the second end's "§")
_SECTION = re.compile(r"§\s?(\d+(?:\.\d+)?)(?:" + _DASH + r"§\s?(\d+(?:\.\d+)?)|[-–](\d+(?:\.\d+)?))?")
# A12 only where a note is meant: after "model.md ", or as an item of a parenthesised list
# or right after "(", ", ", "; " -- "(P4, A1)", "(LE above TE, A2)", "docs/model.md A15"
_A_TAG = re.compile(r"(?:(?<=model\.md\s)|(?<=[(,;]\s)|(?<=\())A(\d{1,2})(?:" + _DASH + r"A(\d{1,2}))?"
                    r"(?=[\s),;:.]|$)")
_OTHER_DOC = re.compile(r"([\w./-]+\.(?:md|rst|txt))\s*,?\s*$")


def _expand(lo: str, hi: str | None) -> list[str]:
    """'46', '49' -> ['46', ..., '49']; '4.3', '4.6' -> ['4.3', ..., '4.6']; else the ends."""
    if hi is None:
        return [lo]
    if "." not in lo and "." not in hi and int(lo) <= int(hi):
        return [str(n) for n in range(int(lo), int(hi) + 1)]
    if "." in lo and "." in hi:
        (a, b), (c, d) = lo.split("."), hi.split(".")
        if a == c and int(b) <= int(d):
            return [f"{a}.{n}" for n in range(int(b), int(d) + 1)]
    if "." in lo and "." not in hi and lo.split(".")[0] == hi:
        return [lo]  # "§4.2-4": the end is the same section
    return [lo, hi]


def text_chunks(source: str) -> list[tuple[int, str]]:
    """(line, text) of every comment and string literal of a Python source."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type in (tokenize.COMMENT, tokenize.STRING) or tok.type == getattr(tokenize, "FSTRING_MIDDLE", -1):
            out.append((tok.start[0], tok.string))
    return out


def _tags_at(text: str) -> list[tuple[tuple[str, str], int]]:
    """Tags cited in one comment or string, each with its offset in ``text``."""
    found: list[tuple[tuple[str, str], int]] = []
    for m in _P_TAG.finditer(text):
        found += [(("P", n), m.start()) for n in _expand(m.group(1), m.group(2) or m.group(3))]
    for m in _SECTION.finditer(text):
        before = text[:m.start()].rsplit("\n", 1)[-1]
        other = _OTHER_DOC.search(before)
        if other and not other.group(1).endswith("model.md"):
            continue  # another document's section
        found += [(("§", n), m.start()) for n in _expand(m.group(1), m.group(2) or m.group(3))]
    for m in _A_TAG.finditer(text):
        found += [(("A", n), m.start()) for n in _expand(m.group(1), m.group(2))]
    return found


def tags_in_text(text: str) -> set[tuple[str, str]]:
    """Tags cited in one comment or string: {("P", "13"), ("§", "4.2"), ("A", "15"), ...}."""
    return {tag for tag, _ in _tags_at(text)}


def cited_tags(root: Path = PACKAGE) -> dict[tuple[str, str], list[str]]:
    """Every tag cited in the ``.py`` files under ``root`` -> the 'file:line' places citing it."""
    where: dict[tuple[str, str], list[str]] = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        for line, text in text_chunks(path.read_text(encoding="utf-8")):
            for tag, offset in _tags_at(text):
                place = f"{rel}:{line + text.count(chr(10), 0, offset)}"
                if place not in where.setdefault(tag, []):
                    where[tag].append(place)
    return where


# ---- what the document defines --------------------------------------------------------
def document_tags(doc: str) -> dict[str, list[str]]:
    """{"P": [...], "§": [...], "A": [...]} defined by the document (with repeats)."""
    equations = []
    for body in re.findall(r"\\tag\{([^}]*)\}", doc):
        for m in _P_TAG.finditer(body):
            equations.extend(_expand(m.group(1), m.group(2) or m.group(3)))
    sections = re.findall(r"^#{1,6}\s+§(\d+(?:\.\d+)?)(?=\s)", doc, flags=re.M)
    part = re.split(r"^## §11\b", doc, maxsplit=1, flags=re.M)
    notes = re.split(r"^## ", part[1], maxsplit=1, flags=re.M)[0] if len(part) == 2 else ""
    ambiguities = re.findall(r"^\|\s*A(\d+)\s*\|", notes, flags=re.M)
    return {"P": equations, "§": sections, "A": ambiguities}


def missing_tags(cited: dict[tuple[str, str], list[str]], doc: str) -> list[str]:
    defined = {kind: set(values) for kind, values in document_tags(doc).items()}
    return [f"{kind}{number} (cited at {', '.join(places)})"
            for (kind, number), places in sorted(cited.items()) if number not in defined[kind]]


# ---- tests -------------------------------------------------------------------------------
@pytest.mark.slow  # several seconds: the full tier keeps it, the quick tier stays the edit loop
def test_every_tag_cited_in_the_package_is_in_the_model_document():
    cited = cited_tags()
    # the scan sees the package's citations at all (guards against a regex that matches nothing)
    assert {("P", "13"), ("P", "47"), ("§", "4.2"), ("§", "8"), ("A", "15"), ("A", "1")} <= set(cited)
    missing = missing_tags(cited, DOC.read_text(encoding="utf-8"))
    assert not missing, "tags cited in wingbo/ but not defined in docs/model.md:\n" + "\n".join(missing)


def test_the_model_document_defines_each_tag_once():
    tags = document_tags(DOC.read_text(encoding="utf-8"))
    assert sorted(tags["P"], key=int) == [str(n) for n in range(1, 53)]  # P1..P52, each in one \tag
    sections = set(tags["§"])
    assert len(sections) == len(tags["§"])
    assert {str(n) for n in range(1, 12)} <= sections  # §1..§11 as the paper's model is laid out
    assert {f"4.{n}" for n in range(1, 7)} <= sections
    assert tags["A"] == [str(n) for n in range(1, 19)]  # A1..A18, in order


def test_no_file_of_the_package_names_the_absent_specification():
    offenders = []
    for path in sorted(PACKAGE.rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary files
        offenders += [f"{path.relative_to(ROOT)}:{i}" for i, line in enumerate(text.splitlines(), 1)
                      if SPEC_FILE_NAME in line]
    assert not offenders, f"cite docs/model.md instead of {SPEC_FILE_NAME}.md at: " + ", ".join(offenders)


def test_tag_grammar():
    def tags(text):
        return sorted(f"{k}{n}" for k, n in tags_in_text(text))

    assert tags("(P13)") == ["P13"]
    assert tags("positive parts, P46-P49") == ["P46", "P47", "P48", "P49"]
    assert tags("(P9, P10, P39)") == ["P10", "P39", "P9"]
    assert tags("(P17)-(P20)") == ["P17", "P18", "P19", "P20"]
    assert tags("P6-8 and (P39)  -> slack, (P51) - 1") == ["P39", "P51", "P6", "P7", "P8"]
    assert tags("spec §4.1-4.2 and §2-§4; §3/§10") == ["§10", "§2", "§3", "§4", "§4.1", "§4.2"]
    assert tags("(P4, A1)") == ["A1", "P4"]
    assert tags("x = c/2 (LE above TE, A2)") == ["A2"]
    assert tags("Note (docs/model.md A15): for m = 30 g") == ["A15"]
    assert tags("(docs/model.md §1, A14: it reproduces both") == ["A14", "§1"]
    assert tags("a reconstruction, docs/model.md A12; its") == ["A12"]
    # not tags: the objective, subscripts, words and hex, GPU names, another document's sections
    assert tags("P* = P_m / m, P(t), p1 t^5, HTTP2, 0x1P3, P2P, np.P1x, A100 GPU, A4paper") == []
    assert tags("see CAND_BASELINE.md §3") == []
    assert tags("the A1 note") == []  # an A number in running prose is not read as a citation


def test_a_tag_missing_from_the_document_is_reported():
    doc = DOC.read_text(encoding="utf-8")
    cited = {tag: ["fake.py:1"] for tag in tags_in_text("(P13, P53; docs/model.md §4.2, §14, A19) and A18)")}
    assert sorted(missing_tags(cited, doc)) == ["A19 (cited at fake.py:1)", "P53 (cited at fake.py:1)",
                                                "§14 (cited at fake.py:1)"]

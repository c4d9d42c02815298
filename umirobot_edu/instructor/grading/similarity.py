"""Similarity of each submission to the library, the instructor's solution and the batch: a flag, never a score.

``grade`` ends with this pass (and ``umirobot-edu similarity BUNDLE OUT``,
in :mod:`.commands`, reruns it alone, e.g. with another threshold). It compares each submission's
code with `copydetect <https://github.com/blingenf/copydetect>`_ (winnowed
fingerprints of the tokenised code: names become ``V``/``F``, strings ``S``,
whitespace and comments vanish, so renaming variables or reformatting changes
nothing) against

* ``library:<path>``: every module of the students' library
  (``umirobot_edu`` without ``instructor``: what the student edition ships);
* ``solution``: the instructor notebook (what counts of it: its ``### BEGIN/END
  SOLUTION`` regions and instructor-only cells, the rest being the handout);
* ``submission:<name>``: every other submission whose results are in
  ``OUT/results`` (the batch, across runs: regrading one submission compares it
  with all the others again).

The handout's own code (the code cells of the student version: signatures,
stubs, public self-checks) is copydetect's *boilerplate*: its fingerprints are
removed from every file, so copying the handout is not similarity and does not
count in a submission's size. A match shorter than :data:`NOISE_THRESHOLD`
tokenised characters is ignored; one of :data:`GUARANTEE_THRESHOLD` or more is
always found. A submission's *score* against a source is copydetect's: the
fraction of the submission's own (non-handout) code found in that source. A
pair is *flagged* when the score is above the threshold (``--similarity-threshold``,
default :data:`DEFAULT_THRESHOLD`) and the shared code is at least
:data:`MIN_MATCHED` tokenised characters (about a five-line function), so a
submission with almost no code of its own is not flagged for sharing one line.

Written (all 0600; the folder ``similarity/`` 0700)::

    OUT/similarity/<name>.py   the code compared: the submission's code cells, '# %% cell N' between them
    OUT/similarity.json        parameters, each submission's highest match, every pair (read by the gradebook)
    OUT/similarity.csv         submission, against, score, matched, cells, flagged
    OUT/similarity.html        copydetect's report: the flagged pairs, their shared code highlighted

A flag is for the instructor to look at, never a mark: nothing here reads or
writes ``results/``, and the ``similarity`` column appears only in
``gradebook.csv``, not in the LMS exports or the students' feedback.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import is_result_name

__all__ = ["NOISE_THRESHOLD", "GUARANTEE_THRESHOLD", "DEFAULT_THRESHOLD", "MIN_MATCHED", "MAX_CODE_CHARS",
           "SimilarityUnavailable", "Pair", "Report", "notebook_code", "solution_code", "handout_code",
           "library_sources", "store_code", "require", "compute", "load_column", "check_threshold", "describe", "summary"]

#: copydetect's noise threshold k: a shared run of fewer tokenised characters is never a match
#: (``V=V.V(V,V=V)``, one typical line, is 12); 30 is about two lines
NOISE_THRESHOLD = 30
#: copydetect's guarantee threshold: a shared run this long is always found (winnowing window
#: ``GUARANTEE - NOISE + 1`` keeps the fingerprinting of a large submission fast)
GUARANTEE_THRESHOLD = 40
#: the score (fraction of a submission's own code found in one source) from which a pair is flagged
DEFAULT_THRESHOLD = 0.5
#: a flagged pair shares at least this many tokenised characters (about a five-line function)
MIN_MATCHED = 120
#: code compared per submission: beyond it the submission is flagged for reading by hand
MAX_CODE_CHARS = 200_000
#: a notebook file larger than this is not read (flagged for reading by hand)
MAX_NOTEBOOK_BYTES = 50_000_000

DIR_NAME, JSON_NAME, CSV_NAME, HTML_NAME = "similarity", "similarity.json", "similarity.csv", "similarity.html"
FORMAT = "umirobot-edu-similarity"
CELL_MARK = "# %% cell "
#: roster.result_name's alphabet (letters and digits of any script, NFC, and . _ -): safe in a path and in HTML
_SAFE_NAME = is_result_name
INSTALL_HINT = "pip install 'umirobot-edu[instructor]'"


class SimilarityUnavailable(RuntimeError):
    """copydetect is not installed; ``str()`` says how to install it."""


@dataclass
class Pair:
    """One submission against one source."""

    submission: str
    against: str  # "library:<path>", "solution" or "submission:<name>"
    score: float  # fraction of the submission's own code found in ``against`` (0..1)
    matched: int  # tokenised characters of the submission found in ``against``
    cells: list[int] = field(default_factory=list)  # the submission's notebook cells holding that code
    flagged: bool = False


@dataclass
class Report:
    """What one similarity pass found (``similarity.json``)."""

    threshold: float
    best: dict[str, Pair | None]  # submission -> its highest pair (None: no code of its own)
    pairs: list[Pair]
    notes: dict[str, str]  # submission -> why it could not be compared in full
    hashes: dict[str, str]  # submission -> sha256 of the code compared

    def flagged(self) -> list[Pair]:
        return [p for p in self.pairs if p.flagged]


# -- the code of a notebook ----------------------------------------------------------------------
def _cell_source(cell: dict) -> str:
    source = cell.get("source", "")
    if isinstance(source, list):
        return "".join(s for s in source if isinstance(s, str))
    return source if isinstance(source, str) else ""


def _without_magics(source: str) -> str:
    # IPython's %magic and !shell lines are not Python; the rest of the cell still is
    return "\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!")))


def notebook_code(path: str | Path) -> tuple[str, str]:
    """The code cells of notebook ``path`` as one Python text, and why it is incomplete ("" if it is not).

    Cells are separated by ``# %% cell N`` (N: the cell's index in the
    notebook; a comment, so it is not compared). Markdown, raw cells and
    outputs are left out; a syntax error does not matter (the tokeniser reads
    any text). An unreadable file gives no code and says why; code beyond
    :data:`MAX_CODE_CHARS` is cut and said so.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_NOTEBOOK_BYTES:
            return "", f"not compared: the notebook is {size} bytes (over {MAX_NOTEBOOK_BYTES}); read it by hand"
        data = json.loads(p.read_text(encoding="utf-8", errors="replace"))
    except (OSError, ValueError, RecursionError) as exc:
        return "", f"not compared: unreadable notebook ({type(exc).__name__})"
    cells = data.get("cells") if isinstance(data, dict) else None
    if not isinstance(cells, list):
        return "", "not compared: not a notebook (no list of cells)"
    parts = [f"{CELL_MARK}{i}\n{_without_magics(_cell_source(c))}\n" for i, c in enumerate(cells)
             if isinstance(c, dict) and c.get("cell_type") == "code" and _cell_source(c).strip()]
    code = "".join(parts)
    if len(code) > MAX_CODE_CHARS:
        return code[:MAX_CODE_CHARS], (f"compared in part: {len(code)} characters of code, only the first "
                                       f"{MAX_CODE_CHARS} compared; read the rest by hand")
    return code, ""


def solution_code(notebook: str | Path) -> str:
    """The instructor notebook's code cells, as one Python text (see :func:`notebook_code`).

    Compared with the handout as boilerplate, what counts of it is what the
    student version lacks: the solution regions (with the lines around them,
    so a copy is found across a function's ``def`` line too) and the
    instructor-only cells.
    """
    code, note = notebook_code(notebook)
    if note:
        raise ValueError(f"the instructor notebook {notebook}: {note}")
    return code


def handout_code(student_version) -> str:
    """The code cells of an assignment's student version (a notebook node): the boilerplate nobody is flagged for."""
    return "\n".join(_without_magics(c.source) for c in student_version.cells if c.cell_type == "code") + "\n"


def library_sources() -> dict[str, str]:
    """``{"library:umirobot_edu/...py": source}``: every module of the students' library (not ``instructor``)."""
    package = Path(__file__).resolve().parents[2]  # grading -> instructor -> umirobot_edu
    found = {}
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent)
        if "instructor" in rel.parts or "__pycache__" in rel.parts:
            continue
        found[f"library:{rel.as_posix()}"] = path.read_text(encoding="utf-8", errors="replace")
    return found


# -- what a pass keeps in OUT --------------------------------------------------------------------
def _code_dir(out: Path) -> Path:
    folder = out / DIR_NAME
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)  # students' code
    return folder


def store_code(out_dir: str | Path, name: str, notebook: str | Path | None) -> str:
    """Keep submission ``name``'s code as ``OUT/similarity/<name>.py`` (0600); return why it is incomplete.

    ``notebook`` None (a folder without one notebook) removes any earlier copy:
    the submission has no code to compare.
    """
    if not _SAFE_NAME(name):
        raise ValueError(f"submission name {name!r}: expected a results name (letters and digits of any script, "
                         "in NFC, '.', '_' or '-'; what roster.result_name makes of a name)")
    folder = _code_dir(Path(out_dir))
    target, note_path = folder / f"{name}.py", folder / f"{name}.note"
    if notebook is None:
        target.unlink(missing_ok=True)
        write_atomic(note_path, "not compared: no notebook")
        return "not compared: no notebook"
    code, note = notebook_code(notebook)
    write_atomic(target, code)
    if note:
        write_atomic(note_path, note)
    else:
        note_path.unlink(missing_ok=True)
    return note


def _graded_names(out: Path) -> list[str]:
    return sorted(p.stem for p in (out / "results").glob("*.json"))


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _cells_of(code: str, slices) -> list[int]:
    """The notebook cells (``# %% cell N`` marks) holding the characters in copydetect's ``slices``."""
    marks = [(m.start(), int(m.group(1))) for m in re.finditer(r"^# %% cell (\d+)$", code, re.M)]
    cells = set()
    for start in (int(s) for s in slices[0]):
        before = [cell for offset, cell in marks if offset <= start]
        if before:
            cells.add(before[-1])
    return sorted(cells)


# -- the pass ------------------------------------------------------------------------------------
def check_threshold(threshold: float) -> float:
    """``threshold`` as a float in [0, 1], or ``ValueError`` saying what was expected."""
    try:
        value = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"the similarity threshold must be a number between 0 and 1, got {threshold!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"the similarity threshold must be between 0 and 1 (a fraction of a submission's "
                         f"code), got {threshold!r}")
    return value


def require() -> None:
    """Raise :class:`SimilarityUnavailable` (saying how to install it) unless copydetect can be imported."""
    _copydetect()


def _copydetect():
    try:
        import copydetect
    except ImportError:
        raise SimilarityUnavailable(f"the similarity report needs copydetect ({INSTALL_HINT}); "
                                    "or grade with --no-similarity") from None
    return copydetect


def compute(assignment, out_dir: str | Path, handout: str, threshold: float = DEFAULT_THRESHOLD) -> Report:
    """Compare every graded submission kept in ``OUT/similarity/`` and write the JSON, CSV and HTML.

    ``assignment`` is a loaded :class:`~.runner.Assignment` (its notebook is
    the solution); ``handout`` the code of its student version
    (:func:`handout_code`), the boilerplate. Reads nothing in
    ``OUT/results`` but the names; writes nothing there.
    """
    threshold = check_threshold(threshold)
    copydetect = _copydetect()
    from copydetect import CodeFingerprint, compare_files

    _Detector = _detector_class()

    out = Path(out_dir)
    folder = _code_dir(out)
    window = GUARANTEE_THRESHOLD - NOISE_THRESHOLD + 1

    def fingerprint(name: str, code: str, boilerplate, win: int = window):
        # fp=: copydetect reads the text given, and shows `name` in its report
        return CodeFingerprint(name, NOISE_THRESHOLD, win, boilerplate, language="python", fp=io.StringIO(code))

    # copydetect's own boilerplate step: every k-gram of the handout (window 1) is dropped everywhere
    import numpy as np
    boilerplate = np.unique(np.array(sorted(fingerprint("handout", handout, None, 1).hashes)))

    notes, hashes, codes = {}, {}, {}
    for name in _graded_names(out):
        note_path, code_path = folder / f"{name}.note", folder / f"{name}.py"
        if note_path.is_file():
            notes[name] = note_path.read_text(encoding="utf-8", errors="replace")
        if code_path.is_file():
            codes[name] = code_path.read_text(encoding="utf-8", errors="replace")
            hashes[name] = _sha(codes[name])
        elif name not in notes:
            notes[name] = "not compared: its code was not kept (graded before similarity was reported)"
    subs = {f"submission:{n}": fingerprint(f"submission:{n}", c, boilerplate) for n, c in codes.items()}
    refs = {"solution": fingerprint("solution", solution_code(assignment.notebook), boilerplate)}
    refs.update({k: fingerprint(k, v, boilerplate) for k, v in library_sources().items()})

    pairs: list[Pair] = []
    best: dict[str, Pair | None] = {}
    for test, test_fp in subs.items():
        name = test.split(":", 1)[1]
        candidates = []
        for ref, ref_fp in {**subs, **refs}.items():
            if ref == test:
                continue
            matched, (score, _), (slices, _) = compare_files(test_fp, ref_fp)
            if score <= 0:
                continue
            candidates.append(Pair(name, ref, round(float(score), 4), int(matched), _cells_of(codes[name], slices),
                                   bool(score > threshold and matched >= MIN_MATCHED)))
        if test_fp.token_coverage:
            best[name] = max(candidates, key=lambda p: (p.flagged, p.score, p.matched), default=None) \
                or Pair(name, "", 0.0, 0)
        else:
            best[name] = None
            notes.setdefault(name, "no code of its own (only the handout's)")
        top_library = max((p for p in candidates if p.against.startswith("library:")),
                          key=lambda p: p.score, default=None)
        # every pair with the solution and a peer; of the library, the top module and any flagged one
        pairs += [p for p in candidates if not p.against.startswith("library:") or p.flagged or p is top_library]
    report = Report(threshold, best, sorted(pairs, key=lambda p: (p.submission, -p.score, p.against)),
                    notes, hashes)
    html = None
    if report.flagged():
        detector = _Detector({(p.submission, p.against) for p in report.flagged()}, noise_t=NOISE_THRESHOLD,
                             guarantee_t=GUARANTEE_THRESHOLD, display_t=threshold, autoopen=False, silent=True,
                             truncate=True, force_language="python", out_file=str(out / HTML_NAME))
        detector.test_files = list(subs)
        detector.ref_files = list(subs) + list(refs)
        detector.file_data = {**subs, **refs}  # fingerprinted above: copydetect reads no file itself
        detector.run()
        html = detector.generate_html_report(output_mode="return")
    _write(out, report, html, copydetect.__version__)
    return report


def _detector_class():
    from copydetect import CopyDetector

    class Detector(CopyDetector):
        """copydetect's detector whose report lists the flagged pairs only (not every one above
        the display threshold: a pair must also share :data:`MIN_MATCHED` characters)."""

        def __init__(self, flagged: set[tuple[str, str]], **kwargs):
            super().__init__(**kwargs)
            self.flagged = flagged

        def get_copied_code_list(self):
            def named(test: str, ref: str) -> bool:
                return (test.split(":", 1)[1], ref) in self.flagged or \
                    (ref.split(":", 1)[-1], test) in self.flagged  # a pair of submissions, either way round
            return [c for c in super().get_copied_code_list() if named(c[2], c[3])]

    return Detector


def _write(out: Path, report: Report, html: str | None, version: str) -> None:
    params = {"noise_threshold": NOISE_THRESHOLD, "guarantee_threshold": GUARANTEE_THRESHOLD,
              "threshold": report.threshold, "min_matched": MIN_MATCHED, "max_code_chars": MAX_CODE_CHARS,
              "copydetect": version}
    data = {"format": FORMAT, "parameters": params,
            "submissions": {n: {"sha256": report.hashes.get(n, ""), "note": report.notes.get(n, ""),
                                "best": asdict(report.best[n]) if report.best.get(n) else None}
                            for n in sorted(set(report.best) | set(report.notes))},
            "pairs": [asdict(p) for p in report.pairs]}
    table = [["submission", "against", "score", "matched", "cells", "flagged"]]
    table += [[p.submission, p.against, f"{p.score:.3f}", str(p.matched), " ".join(map(str, p.cells)),
               "yes" if p.flagged else ""] for p in report.pairs]
    table += [[n, "", "", "", "", note] for n, note in sorted(report.notes.items())]
    if html is None:
        html = ("<!DOCTYPE html><meta charset='utf-8'><title>similarity</title>"
                f"<p>No pair above the threshold {report.threshold:g} sharing at least {MIN_MATCHED} "
                "tokenised characters; similarity.csv lists every score.</p>\n")
    write_atomic(out / JSON_NAME, json.dumps(data, indent=1))
    write_atomic(out / CSV_NAME, csv_text(table))
    write_atomic(out / HTML_NAME, html)


# -- the gradebook's column ----------------------------------------------------------------------
def describe(pair: Pair | None) -> str:
    """The gradebook cell of a submission's highest pair: ``FLAG 93% library:umirobot_edu/...`` or ``12% solution``."""
    if pair is None:
        return "no code of its own"
    if not pair.against:
        return "0% (nothing in common)"
    return f"{'FLAG ' if pair.flagged else ''}{100 * pair.score:.0f}% {pair.against}"


def load_column(out_dir: str | Path) -> dict[str, str]:
    """``{submission: gradebook cell}`` from ``OUT/similarity.json``; {} when there is none.

    A submission whose kept code no longer matches what was compared (it was
    regraded without the similarity pass) reads ``not checked``; one the pass
    could not compare in full says so.
    """
    out = Path(out_dir)
    try:
        data = json.loads((out / JSON_NAME).read_text(encoding="utf-8"))
        entries = data["submissions"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    column = {}
    for name in _graded_names(out):
        entry = entries.get(name) if isinstance(entries, dict) else None
        code = out / DIR_NAME / f"{name}.py"
        if not isinstance(entry, dict):
            column[name] = "not checked"
            continue
        if code.is_file() and _sha(code.read_text(encoding="utf-8", errors="replace")) != entry.get("sha256"):
            column[name] = "not checked (changed since the similarity pass)"
            continue
        best = entry.get("best")
        try:
            cell = describe(Pair(**best)) if best else ""
        except TypeError:
            cell = ""
        note = entry.get("note", "")
        if note and note.startswith(("compared in part", "not compared")):
            cell = f"FLAG {note}" + (f"; {cell}" if cell else "")  # what was not compared needs a reader
        column[name] = cell or note or "no code of its own"
    return column


# -- command line --------------------------------------------------------------------------------
def summary(report: Report) -> str:
    flagged = report.flagged()
    lines = [f"similarity: {len(flagged)} pair(s) at or above {report.threshold:g} "
             f"(of {len(report.best)} submission(s) compared)"]
    lines += [f"  FLAG {p.submission} ~ {p.against}: {100 * p.score:.0f}% ({p.matched} shared)" for p in flagged]
    lines += [f"  {n}: {note}" for n, note in sorted(report.notes.items()) if not note.startswith("no code")]
    return "\n".join(lines)

"""Licences, citation and the laptop docs (issue 24, item 5): what the package says it is, and that it ships it.

The code is MIT (``LICENSE``); the text of the lectures, the quizzes and the docs
is CC BY 4.0 (``LICENSES/CC-BY-4.0.txt``, the legal code, not a summary). The
wheel is built here from a copy of ``pyproject.toml``, the README and the licence
files around an empty package (the PEP 517 hook of this environment's
setuptools, offline): the licence metadata is what pyproject.toml makes of it,
whatever the rest of the build does. The student edition's wheel has the same
checks in tests/test_release.py.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from email.parser import HeaderParser
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
EXPRESSION = "MIT AND CC-BY-4.0"
LICENCE_FILES = ("LICENSE", "LICENSES/CC-BY-4.0.txt")
#: Markdown files whose relative links must lead to a file of this tree
LINKED_DOCS = ("README.md", "CHANGELOG.md", "firmware/README.md", *sorted(
    p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")))


def pyproject_version() -> str:
    return re.search(r'^version = "([^"]+)"$', (ROOT / "pyproject.toml").read_text(), re.M).group(1)


def test_pyproject_names_both_licences_and_their_files():
    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(rf'^license = "{EXPRESSION}"$', text, re.M), "pyproject.toml: license = ..."
    assert re.search(r'^license-files = \["LICENSE", "LICENSES/\*\.txt"\]$', text, re.M)
    for name in LICENCE_FILES:
        assert (ROOT / name).is_file(), name


def test_the_texts_are_the_licences_themselves():
    mit = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert mit.startswith("MIT License") and "Permission is hereby granted, free of charge" in mit
    cc = (ROOT / "LICENSES" / "CC-BY-4.0.txt").read_text(encoding="utf-8")
    assert len(cc) > 15000, "the CC BY 4.0 legal code is about 17,000 characters, not a summary"
    assert "Attribution 4.0 International" in cc
    assert "Creative Commons Attribution 4.0 International Public License" in cc
    for n, title in enumerate(("Definitions", "Scope", "License Conditions", "Sui Generis Database Rights",
                               "Disclaimer of Warranties and Limitation of Liability", "Term and Termination",
                               "Other Terms and Conditions", "Interpretation"), 1):
        assert f"Section {n} – {title}." in cc, f"section {n} of the legal code"
    assert "ShareAlike" not in cc and "NonCommercial" not in cc  # BY, not BY-SA or BY-NC


def test_the_wheel_declares_both_licences_and_ships_both_texts(tmp_path):
    project = tmp_path / "project"
    (project / "umirobot_edu").mkdir(parents=True)
    (project / "umirobot_edu" / "__init__.py").write_text("")
    for name in ("pyproject.toml", "README.md", *LICENCE_FILES):
        (project / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, project / name)
    out = tmp_path / "dist"
    build = subprocess.run([sys.executable, "-c", "import sys, setuptools.build_meta as b; "
                            "print(b.build_wheel(sys.argv[1]))", str(out)],
                           capture_output=True, text=True, cwd=project, timeout=300)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = zipfile.ZipFile(out / build.stdout.strip().splitlines()[-1])
    dist_info = next(n.split("/")[0] for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    metadata = HeaderParser().parsestr(wheel.read(f"{dist_info}/METADATA").decode())
    assert metadata["License-Expression"] == EXPRESSION
    assert sorted(metadata.get_all("License-File")) == sorted(LICENCE_FILES)
    for name in LICENCE_FILES:
        shipped = wheel.read(f"{dist_info}/licenses/{name}")
        assert shipped == (ROOT / name).read_bytes(), name


def test_citation_file_names_this_version_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert {"cff-version", "message", "title", "authors"} <= set(cff)  # the keys CFF 1.2.0 requires
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software" and cff["title"] == "umirobot-edu"
    assert cff["version"] == pyproject_version(), "CITATION.cff's version is pyproject.toml's"
    assert cff["authors"] == [{"name": "the umirobot-edu authors"}]
    assert cff["license"] == "MIT"  # a CFF list of licences would mean "either"; the CC text is in the message
    assert "CC BY 4.0" in cff["message"]
    paper = cff["preferred-citation"]
    assert {"type", "title", "authors"} <= set(paper)  # a CFF reference's required keys
    assert paper["title"].startswith("UMIRobot: An Open-{Software, Hardware} Low-Cost Robotic Manipulator")
    assert [a["family-names"] for a in paper["authors"]] == ["Marinho", "Lin", "Zhao"]


def test_the_serial_page_names_every_systems_ports():
    page = (ROOT / "docs" / "serial-ports.md").read_text(encoding="utf-8")
    for name in ("ttyACM", "ttyUSB", "dialout", "cu.usbmodem", "cu.usbserial", "cu.wchusbserial",
                 "COM", "Device Manager", "Ports (COM & LPT)", "CH340", "list_ports"):
        assert name in page, name
    assert "[docs/serial-ports.md](docs/serial-ports.md)" in (ROOT / "README.md").read_text()


def relative_links(path: Path) -> list[str]:
    """The targets of a Markdown file's relative links (no URL, no anchor of the same page)."""
    targets = re.findall(r"\]\(([^)\s]+)\)", path.read_text(encoding="utf-8"))
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


@pytest.mark.parametrize("doc", LINKED_DOCS)
def test_every_relative_link_leads_to_a_file(doc):
    path = ROOT / doc
    broken = [t for t in relative_links(path) if not (path.parent / t).exists()]
    assert not broken, f"{doc} links to what does not exist: {broken}"


def test_the_link_check_can_fail(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("[here](here.md), [a site](https://example.org/x), [a part](#part), [gone](gone.md#a)\n")
    (tmp_path / "here.md").write_text("")
    assert relative_links(page) == ["here.md", "gone.md"]
    assert [t for t in relative_links(page) if not (tmp_path / t).exists()] == ["gone.md"]

"""The documentation: the generated reference against the code, the records, the README, and the
site built strictly and opened in headless Chromium."""

from __future__ import annotations

import dataclasses
import functools
import html
import http.server
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
import typer.main
import yaml

from imitcli.cli import app
from imitcli.config import SCHEMAS, compose

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RECORDS = DOCS / "records"
CHROMIUM = shutil.which("chromium")
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")


@functools.cache
def reference() -> ModuleType:
    """docs/_hooks/reference.py, the mkdocs hook that generates the reference pages."""
    spec = importlib.util.spec_from_file_location("docs_reference", DOCS / "_hooks" / "reference.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _walk(prefix: str, group: object) -> Iterator[tuple[str, object]]:
    for name, cmd in group.commands.items():  # type: ignore[attr-defined]
        if hasattr(cmd, "commands"):
            yield from _walk(f"{prefix} {name}", cmd)
        else:
            yield f"{prefix} {name}", cmd


# ------------------------------------------------------------------------------- generated reference
def test_cli_reference_lists_every_command_and_option() -> None:
    text = reference().cli_markdown()
    commands = dict(_walk("imitcli", typer.main.get_command(app)))
    assert len(commands) == 13  # the 12 top-level commands and `weights convert`
    headings = re.findall(r"^## `(imitcli [^`]+)`$", text, re.MULTILINE)
    assert sorted(headings) == sorted(commands)
    for path, cmd in commands.items():
        section = text.split(f"## `{path}`", 1)[1].split("\n## ", 1)[0]
        assert html.escape((cmd.help or "").strip(), quote=False) in section  # type: ignore[attr-defined]
        for param in cmd.params:  # type: ignore[attr-defined]
            name = param.opts[0] if param.param_type_name == "option" else param.name.upper()
            assert f"`{name}`" in section, f"{path}: {name} missing"
    deploy = text.split("## `imitcli deploy`", 1)[1].split("\n## ", 1)[0]
    options = [p for p in commands["imitcli deploy"].params if p.param_type_name == "option"]  # type: ignore[attr-defined]
    assert deploy.count("| `--") == len(options) == 17  # every deploy option, one row each


def test_config_reference_lists_every_group_and_key_with_its_default_and_range() -> None:
    text = reference().config_markdown()
    groups: set[str] = set()
    for schema in SCHEMAS.values():
        for f in dataclasses.fields(schema):
            value = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if dataclasses.is_dataclass(value):
                groups.add(f.name)
                assert f"## `{f.name}`" in text
                for key in dataclasses.fields(value):
                    assert f"| `{f.name}.{key.name}` |" in text, f"{f.name}.{key.name} missing"
            else:
                assert f"| `{f.name}` |" in text
    assert {"scene", "camera", "dagger", "perception", "head", "onrobot", "gamepad", "person"} <= groups
    for folder in (ROOT / "conf").iterdir():
        for option in folder.glob("*.yaml") if folder.is_dir() and folder.name != "experiment" else ():
            assert f"`{folder.name}={option.stem}`" in text
    for preset in (ROOT / "conf" / "experiment").glob("*.yaml"):
        assert f"`{preset.stem}`" in text
    # The default is what conf/ composes (here it differs from the schema's), the range the schema's.
    train = compose("train", [])
    row = next(line for line in text.splitlines() if line.startswith("| `dagger.beta0` |"))
    assert f"`{train.dagger.beta0}`" in row and "| (0, 1) |" in row
    row = next(line for line in text.splitlines() if line.startswith("| `backbone.name` |"))
    assert f"`{train.backbone.name}` (schema: `mobilenet`)" in row
    assert "`nature_cnn`" in row.split("|")[4]  # the choices
    row = next(line for line in text.splitlines() if line.startswith("| `perception.images_per_condition` |"))
    assert f"`{train.perception.images_per_condition}`" in row


def _bench_file(folder: Path, name: str, date: str, quick: bool, sections: dict[str, float]) -> None:
    machine = {"cpu": "CPU", "cores": 2, "torch": "2.x", "torch_threads": 1, "load_average": [0.5, 0.4, 0.3]}
    payload = {
        "date": date,
        "quick": quick,
        "machine": {**machine, "git_commit": name},
        "sections": [
            {"name": s, "rows": [{"name": f"{s} rate", "value": v, "unit": "frames/s", "target": "", "met": None}]}
            for s, v in sections.items()
        ],
    }
    (folder / f"{name}.json").write_text(json.dumps(payload))


def test_benchmarks_page_takes_each_benchmark_from_its_newest_full_run(tmp_path: Path) -> None:
    _bench_file(tmp_path, "old", "2026-01-01T10:00:00", False, {"rollout": 60.0, "deploy": 5.5})
    _bench_file(tmp_path, "new", "2026-02-01T10:00:00", False, {"rollout": 84.25})
    _bench_file(tmp_path, "newest-quick", "2026-03-01T10:00:00", True, {"rollout": 1.0, "deploy": 1.0})
    latest = {name: run["machine"]["git_commit"] for name, run, _ in reference().latest_benchmarks(tmp_path)}
    assert latest == {"rollout": "new", "deploy": "old"}
    text = reference().benchmarks_markdown(tmp_path)
    assert "| rollout rate | 84.2 | frames/s |" in text and "| deploy rate | 5.500 | frames/s |" in text
    assert "1.000" not in text  # the --quick run is left out


# ------------------------------------------------------------------------------------------ records
def _nav_pages() -> list[str]:
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]
    found: list[str] = []

    def walk(item: object) -> None:
        if isinstance(item, str):
            found.append(item)
        elif isinstance(item, dict):
            for value in item.values():
                walk(value)
        elif isinstance(item, list):
            for value in item:
                walk(value)

    walk(nav)
    return found


def test_every_record_opens_with_its_provenance_and_is_indexed() -> None:
    records = sorted(RECORDS.glob("2*.md"))
    assert len(records) >= 30
    index = (RECORDS / "index.md").read_text()
    nav = _nav_pages()
    for record in records:
        lines = record.read_text().splitlines()
        assert DATE.match(record.name) and lines[0].startswith(f"# {record.name[:10]} · ")
        heads = [line.split("|")[1].strip() for line in lines[4:8]]
        assert heads == ["command", "commit", "machine", "perception"], record.name
        assert all(re.sub(r"\\\|", "", line).count("|") == 3 for line in lines[4:8]), f"{record.name}: a | in a cell"
        assert f"]({record.name})" in index and f"records/{record.name}" in nav, record.name
        folder = record.with_suffix("")
        for link in re.findall(r"\]\(([^)#]+)\)", record.read_text()):
            if not link.startswith(("http", "../")):
                assert (RECORDS / link).exists(), f"{record.name}: {link}"
        assert not folder.exists() or folder.is_dir()


def test_readme_is_short_starts_with_the_two_commands_and_says_no_dates_runs_or_issues() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    first_block = readme.split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    assert [line.split()[:2] for line in first_block] == [["make", "train"], ["make", "test"]]
    # What a reader reads: the text without link targets (a figure's path names the record it lives in).
    text = re.sub(r"\]\([^)]*\)", "]", readme)
    assert not DATE.search(text)
    assert not re.search(r"\bissues? \d", text, re.IGNORECASE)
    assert not re.search(r"runs/(v\d|repro|s\d_|m_|train_\d|fig)", text)
    for link in re.findall(r"\]\(([^)#]+)", readme):
        assert (ROOT / link).exists(), link


def test_readme_error_example_is_what_imitcli_prints() -> None:
    readme = (ROOT / "README.md").read_text()
    example = readme.split("$ imitcli train dagger.beta0=1.5\n", 1)[1].split("\n", 1)[0]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "IMITCLI_PROGRESS": "0"}
    done = subprocess.run(
        [sys.executable, "-m", "imitcli", "train", "dagger.beta0=1.5"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == example


def test_citation_and_licence() -> None:
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    paper = cff["preferred-citation"]
    assert paper["doi"] == "10.3390/s24010185" and paper["journal"] == "Sensors" and paper["year"] == 2024
    assert paper["authors"][0]["family-names"] == "Sumanasena" and len(paper["authors"]) == 8
    licence = (ROOT / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "the imitcli authors" in licence
    assert 'license = { text = "MIT" }' in (ROOT / "pyproject.toml").read_text()


# ---------------------------------------------------------------------------------- the built site
PROBE = """<!doctype html><html><head><title>probe</title></head><body><pre id="out">pending</pre>
<iframe id="page" width="1280" height="900"></iframe>
<script>
const frame = document.getElementById("page");
frame.addEventListener("load", () => {
  const doc = frame.contentDocument;
  const images = [...doc.images];
  const loaded = images.map(i => i.complete ? null : new Promise(done => { i.onload = i.onerror = done; }));
  Promise.all(loaded).then(() => {
    document.getElementById("out").textContent = JSON.stringify({
      title: doc.title,
      h1: (doc.querySelector("article h1") || {}).textContent,
      nav: [...doc.querySelectorAll("nav.md-nav--primary .md-nav__link")].map(a => a.textContent.trim()),
      images: images.map(i => ({src: i.getAttribute("src"), width: i.naturalWidth})),
    });
  });
});
frame.src = new URLSearchParams(location.search).get("page");
</script></body></html>
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (make setup installs it)")
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_site_holds_every_page_of_the_navigation_and_the_generated_reference(site: Path) -> None:
    for page in _nav_pages():
        assert (site / page).with_suffix(".html").is_file(), page
    cli = (site / "reference" / "cli.html").read_text()
    assert all(path in cli for path, _ in _walk("imitcli", typer.main.get_command(app)))
    config = (site / "reference" / "config.html").read_text()
    assert "dagger.beta0" in config and "onrobot.cutoff_hz" in config
    assert "<!-- generated:" not in cli + config + (site / "benchmarks.html").read_text()


@pytest.fixture(scope="module")
def served(site: Path) -> Iterator[str]:
    (site / "probe.html").write_text(PROBE)
    handler = functools.partial(QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (the base class's name)
        pass


def chromium(*args: str, user_data: Path) -> str:
    base = [
        CHROMIUM or "chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
        f"--user-data-dir={user_data}",
    ]  # fmt: skip
    done = subprocess.run([*base, *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def _probe(url: str, page: str, user_data: Path) -> dict[str, object]:
    dom = chromium("--virtual-time-budget=15000", "--dump-dom", f"{url}/probe.html?page={page}", user_data=user_data)
    out = re.search(r'<pre id="out">(.*?)</pre>', dom, re.DOTALL)
    assert out and out.group(1) != "pending", dom[-2000:]
    return json.loads(out.group(1).replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (make setup as root installs it)")
def test_index_and_a_guide_page_render_in_chromium(served: str, tmp_path: Path) -> None:
    index = _probe(served, "/index.html", tmp_path / "profile")
    assert index["title"] == "imitcli"
    nav = index["nav"]
    assert isinstance(nav, list)
    assert {"Getting started", "Guide", "Robot", "Results", "Reference", "Records"} <= set(nav)
    guide = _probe(served, "/guide/simulator.html", tmp_path / "profile")
    assert guide["title"] == "The simulator and scene files - imitcli"
    assert str(guide["h1"]).rstrip("¶") == "The simulator and scene files"  # ¶: the heading's permalink
    images = guide["images"]
    assert isinstance(images, list)
    scene = [i for i in images if str(i["src"]).endswith("scene.png")]
    assert scene and scene[0]["width"] == 800, images  # the figure loaded: docs/assets/scene.png is 800 px wide
    results = _probe(served, "/results.html", tmp_path / "profile")
    widths = [i["width"] for i in results["images"] if "records/" in str(i["src"])]  # type: ignore[union-attr]
    assert len(widths) == 3 and min(widths) > 0, results["images"]
    # Screenshots of the index and the results page (IMITCLI_DOCS_SCREENSHOTS=docs/assets keeps them).
    keep = os.environ.get("IMITCLI_DOCS_SCREENSHOTS")
    for name, page in (("site_index.png", "/index.html"), ("site_results.png", "/results.html")):
        shot = (Path(keep) if keep else tmp_path) / name
        shot.parent.mkdir(parents=True, exist_ok=True)
        chromium(
            "--virtual-time-budget=15000", "--hide-scrollbars", "--window-size=1280,900",
            f"--screenshot={shot}", f"{served}{page}", user_data=tmp_path / "profile",
        )  # fmt: skip
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""The documentation: the site builds strictly (broken links, anchors and references fail), its math is
rendered when it is built (a reader needs no network), it shows no answer to an exercise outside a folded,
labelled block, and README.md stays the short front door whose links all lead somewhere."""
import ast
import glob
import html
import os
import re
import subprocess
import sys

import pytest
import yaml

from tests.helpers import ROOT


def pages(site_dir):
    return sorted(glob.glob(os.path.join(str(site_dir), "**", "*.html"), recursive=True))


def read(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def test_the_site_builds_strictly(site):
    assert (site / "index.html").is_file()
    # The API reference was rendered from the docstrings, not left as a bare directive, on every page of it.
    api = {os.path.relpath(path, str(site)): read(path) for path in pages(site / "api")}
    assert len(api) >= 5 and not [path for path, page in api.items() if ":::" in page]
    assert "reward_to_go" in api[os.path.join("api", "blocs-data", "index.html")]


def test_no_page_shows_a_sphinx_role(site):
    """``:func:`name``` in a docstring becomes a link to the object (or plain code), not the role's text."""
    for path in pages(site):
        page = read(path)
        role = re.search(r":(mod|func|class|data|meth|attr|exc|obj):<code>[^<]*</code>", page)
        assert role is None, f"{path} shows {role.group(0)}"
    links = "".join(read(path) for path in pages(site / "api"))
    assert re.search(r'class="autorefs autorefs-internal" href="[^"]*#blocs\.fast_paths"', links)


def test_the_essay_page_math_is_rendered_when_the_site_is_built(site):
    """Every formula of the essay page is MathML in the built HTML: a browser with no network, or with
    scripts off, draws it. No raw TeX delimiter is left, and no page loads a script, a style sheet or a font
    from elsewhere."""
    for page, formulas in (("essay", 50), ("essay-baselines", 30)):
        essay = read(site / page / "index.html")
        body = essay.split("<body", 1)[1]
        text = re.sub(r"<annotation[^>]*>.*?</annotation>", "", body, flags=re.S)  # MathML keeps the TeX here
        assert essay.count("<math") > formulas, f"the page {page} has lost its formulas"
        for raw in ("\\(", "\\)", "\\[", "\\]", "$$", "arithmatex"):
            assert raw not in text, f"the page {page} still holds {raw!r}, which a browser would show as it is"
    for path in pages(site):
        page = read(path)
        for src in re.findall(r'<script[^>]+src="([^"]+)"', page) + re.findall(r'<link[^>]+href="([^"]+)"', page):
            # a canonical link names the page, it loads nothing
            if not re.search(r'<link[^>]+rel="canonical"[^>]+href="%s"' % re.escape(src), page):
                assert not re.match(r"([a-z]+:)?//", src), f"{path} loads {src} from the network"


def test_a_broken_anchor_fails_the_build(tmp_path, mkdocs_build):
    """The project's validation settings turn a link to a missing anchor or page into a failed build."""
    with open(os.path.join(ROOT, "mkdocs.yml"), encoding="utf-8") as f:
        config = yaml.safe_load(f)
    config.pop("not_in_nav", None)
    config.pop("hooks", None)  # the math and solution hooks are not what this test is about
    config["plugins"] = ["search"]
    config["nav"] = ["index.md", "other.md"]
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "other.md").write_text("# Other\n\n## A section\n", encoding="utf-8")
    config_file = tmp_path / "mkdocs.yml"

    (docs / "index.md").write_text("# Home\n\n[fine](other.md#a-section)\n", encoding="utf-8")
    config_file.write_text(yaml.safe_dump(config), encoding="utf-8")
    assert mkdocs_build(config_file, tmp_path / "site").returncode == 0

    (docs / "index.md").write_text("# Home\n\n[broken](other.md#no-such-section)\n", encoding="utf-8")
    result = mkdocs_build(config_file, tmp_path / "site")
    assert result.returncode != 0 and "no-such-section" in result.stderr

    (docs / "index.md").write_text("# Home\n\n[missing](missing.md)\n", encoding="utf-8")
    result = mkdocs_build(config_file, tmp_path / "site")
    assert result.returncode != 0 and "missing.md" in result.stderr


def test_readme_is_the_front_door():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    assert len(text.splitlines()) <= 250
    assert "source .venv/bin/activate" in text
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if not re.match(r"[a-z]+://", t)]
    assert local, "README links to no page"
    for target in local:
        assert os.path.exists(os.path.join(ROOT, target)), f"README links to {target}, which does not exist"


ESSAY_REFERENCE = ("Deep Reinforcement Learning - Basic Policy gradient", "IFT-7014: Directed reading",
                   "version 1.1", "https://github.com/RedLeader962/LectureDirigeDRLimplementation")


def test_the_essay_is_referenced_in_full_on_readme_and_home_and_each_essay_heading_names_its_section():
    for page in ("README.md", os.path.join("docs", "index.md")):
        text = read(os.path.join(ROOT, page)).replace("\n", " ")
        for part in ESSAY_REFERENCE:
            assert part in text, f"{page} lacks {part!r}"
        assert text.count("IFT-7014") == 1, f"{page}: the reference is given once"
    count = 0
    for page in ("essay.md", "essay-baselines.md"):
        lines = read(os.path.join(ROOT, "docs", page)).splitlines()
        headings = [i for i, line in enumerate(lines) if re.match(r"#{2,3} ", line)]
        count += len(headings)
        for i in headings:
            note = lines[i + 2]
            assert re.match(r'\*In the essay: 0\.\d(\.\d)?, ".+"', note), f"{page}: {lines[i]!r} names no section"
    assert count >= 10


def test_screenshots_without_chromium_is_one_line(tmp_path):
    """The screenshot tool is for developers with a Chromium; without one it says so and writes nothing."""
    from tests.helpers import assert_usage_error, run_module

    env = {**os.environ, "PATH": str(tmp_path)}
    result = run_module("experiments.screenshots", "--out", str(tmp_path / "images"), env=env)
    assert_usage_error(result, "no Chromium found on the PATH")
    assert not (tmp_path / "images").exists()


def body_lines(path, qualname):
    """The lines of a function's body (its docstring left out) that are long enough to be its own: the code a
    page must not show openly."""
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        source = f.read()
    node = ast.parse(source)
    for name in qualname.split("."):
        node = next(n for n in ast.iter_child_nodes(node)
                    if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and n.name == name)
    body = node.body[1:] if isinstance(node.body[0], ast.Expr) and isinstance(
        getattr(node.body[0], "value", None), ast.Constant) else node.body
    lines = source.splitlines()[body[0].lineno - 1:body[-1].end_lineno]
    code = [line.split("  #")[0].strip() for line in lines]
    return [line for line in code if len(line) >= 30 and not line.startswith("#")]


def visible_text(page_html, hidden_class):
    """The text of a page with its folded blocks of ``hidden_class`` left out and its tags dropped."""
    page_html = re.sub(r'<details class="%s"[^>]*>.*?</details>' % hidden_class, "", page_html, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", "", page_html))


def test_no_page_shows_an_exercise_solution_outside_a_folded_labelled_block(site):
    from docs_hooks.solutions import EXERCISES, SOLUTIONS

    bodies = {}
    for dotted, number in SOLUTIONS.items():
        parts = dotted.split(".")
        for cut in range(len(parts) - 1, 0, -1):
            path = os.path.join(*parts[:cut]) + ".py"
            if os.path.exists(os.path.join(ROOT, path)):
                lines = body_lines(path, ".".join(parts[cut:]))
                assert lines, dotted
                bodies[dotted] = (number, lines)
                break
    assert sorted({number for number, _ in bodies.values()}) == sorted(EXERCISES)
    shown = set()
    for path in pages(site):
        page_html = read(path)
        for block in re.findall(r'<details class="solution"[^>]*>.*?</details>', page_html, flags=re.S):
            opening = block.split(">", 1)[0]
            assert opening == '<details class="solution" data-search-exclude', f"{path}: {opening}> (open, or searched)"
            number = int(re.search(r"Solution to exercise (\d+) \(\w+\): open it after you have tried",
                                   block).group(1))
            text = html.unescape(re.sub(r"<[^>]+>", "", block))
            for dotted, (owner, lines) in bodies.items():
                if any(line in text for line in lines):
                    assert owner == number, f"{path}: {dotted} is labelled exercise {number}"
                    shown.add(dotted)
        text = visible_text(page_html, "solution")
        for dotted, (number, lines) in bodies.items():
            for line in lines:
                assert line not in text, f"{path} shows {dotted} (exercise {number}) openly: {line!r}"
    search = read(site / "search" / "search_index.json").replace("\\n", "\n").replace('\\"', '"')
    for dotted, (number, lines) in bodies.items():
        for line in lines:
            assert line not in search, f"the site's search finds {dotted} (exercise {number}): {line!r}"
    # The check is not vacuous: the essay page does show these listings, folded.
    assert {"blocs.returns.reward_to_go", "blocs.loss.pseudo_loss"} <= shown
    with open(os.path.join(ROOT, "docs", "javascripts", "essay-source.js"), encoding="utf-8") as f:
        assert "details.solution" not in f.read()



def block_of(page_html, first_line):
    """The opening tag of the code block whose text starts with ``first_line``, and the block's text."""
    for match in re.finditer(r'(<div class="[^"]*highlight[^"]*">)<pre><span></span><code>(.*?)</code>', page_html,
                             flags=re.S):
        text = html.unescape(re.sub(r"<[^>]+>", "", match.group(2)))
        if text.startswith(first_line):
            return match.group(1), text
    raise AssertionError(f"no code block starts with {first_line!r}")


def test_console_output_in_columns_keeps_its_columns_and_prose_samples_wrap(site):
    """The benchmark's tables and ``make train``'s epoch rows are marked as columns, which the style sheet does
    not wrap (a row split over two lines would break them); a command with its flags wraps as prose does."""
    samples = (("performance", "env steps per second (steps that entered a batch)"),
               ("training", "run folder: tb_logs/essay-cartpole/"), ("play", "playing tb_logs/"),
               ("debugging", "$ python -m experiments.bisect\n"))
    for page, first_line in samples:
        opening, text = block_of(read(site / page / "index.html"), first_line)
        assert "columns" in opening.split('"')[1].split(), f"{page}: the sample {first_line!r} wraps its rows"
    opening, _ = block_of(read(site / "performance" / "index.html"), "python -m experiments.benchmark [--env")
    assert "columns" not in opening, "a command with its flags is prose-like: it wraps"
    css = read(os.path.join(ROOT, "docs", "stylesheets", "extra.css"))
    rule = re.search(r"\.md-typeset \.columns pre > code \{([^}]*)\}", css)
    assert rule and "white-space: pre;" in rule.group(1), "the style sheet wraps the samples in columns"


README_PICTURES = re.compile(r"!\[[^\]]*\]\(docs/(images/[\w.-]+\.png)\)")


def test_the_pictures_of_the_readme_are_on_the_site(site):
    """The README's pictures are on the home page; the film strip is on the pages about recording, and the
    TensorBoard page shows its pictures itself."""
    pictures = README_PICTURES.findall(read(os.path.join(ROOT, "README.md")))
    assert "images/film-strip-essay-cartpole.png" in pictures and len(pictures) >= 3
    shown = {page: re.findall(r'<img [^>]*src="([^"]+)"', read(site / page / "index.html"))
             for page in ("", "training", "tensorboard")}
    for page, picture in [("", p) for p in pictures] + [("training", pictures[0]), ("tensorboard", pictures[0])]:
        wanted = picture if page == "" else "../" + picture
        assert wanted in shown[page], f"the page /{page} does not show {picture}"
        assert (site / picture).is_file(), picture
    assert "README" not in visible_text(read(site / "tensorboard" / "index.html"), "solution")



TEX_LIKE = re.compile(r"\\[A-Za-z]+|\\[()\[\]]|\$\$|\w_\{|\^\{|\b[A-Za-z]_[A-Za-z0-9]\b|\b[A-Za-z]\^[A-Za-z0-9(]"
                      r"|\b(?:pi|gamma|theta|alpha|nabla|grad|sum_t)\b|<-")
"""What TeX (or TeX spelled out in words) looks like in a page's text: a command, a delimiter, a subscript or a
superscript, a Greek letter or an operator written as a word, an arrow typed as two characters."""
TEX_BEING_WRITTEN = ()
"""Pages being written elsewhere: what the check finds there is reported as a warning, not a failure."""
TEX_TO_CONVERT = ()
"""Pages whose formulas are still typed in Unicode text: reported as a warning until they are drawn as math."""


def shown_text(page_html):
    """The text a reader sees on a page, outside its formulas and its code: the article, the table of
    contents and the navigation, with the labels that screen readers read (a link's title is its target's
    signature: code)."""
    body = page_html.split("<body", 1)[1]
    labels = "\n".join(re.findall(r'aria-label="([^"]*)"', body))
    body = re.sub(r"<(math|code|pre|script|style|svg)\b.*?</\1>", " ", body, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", " ", body) + "\n" + labels)


def test_no_page_shows_tex_like_text_outside_its_formulas(site):
    """A formula in a page, its headings and its table of contents is drawn as math, and a heading's anchor
    reads as words: no page shows TeX's subscripts, commands or spelled-out Greek letters as text. The API
    reference is left out: it shows the docstrings as ``help()`` does, in words, except those the essay's
    pages render beside their formulas, which are checked there."""
    import warnings

    found, pending = [], []
    for path in pages(site):
        name = os.path.relpath(os.path.dirname(path), str(site)).replace(os.sep, "/")  # "." for the home page
        if name.split("/")[0] == "api" or os.path.basename(path) == "404.html":
            continue
        page_html = read(path)
        lines = [line.strip() for line in shown_text(page_html).splitlines() if TEX_LIKE.search(line)]
        anchors = [a for a in re.findall(r'<h[1-6] id="([^"]+)"', page_html) if re.search(r"_t\d|\b[a-z]_[a-z]\b", a)]
        hits = lines + [f"anchor #{a}" for a in anchors]
        (pending if name in TEX_BEING_WRITTEN + TEX_TO_CONVERT else found).extend(f"{name}: {hit}" for hit in hits)
    if pending:
        warnings.warn("TeX-like text on the pages being written or still to convert: " + "; ".join(pending))
    assert not found, "TeX-like text outside the formulas:\n" + "\n".join(found)
    for page, formula in (("essay-baselines", "<msub><mi>s</mi>"), ("exercises", "<mi>γ</mi>")):
        assert formula in read(site / page / "index.html"), f"{page} lost the formula the check is about"


PROBE = """<script>window.__errors = [];
window.addEventListener("error", (e) => window.__errors.push(String(e.message)));
window.addEventListener("load", () => setTimeout(() => {
  // the formulas of the article and of the table of contents beside it (the navigation repeats the latter,
  // folded away at this width)
  const maths = [...document.querySelectorAll("article math, .md-sidebar--secondary math")];
  const text = document.body.innerText;
  document.body.setAttribute("data-probe", JSON.stringify({
    math: maths.length, drawn: maths.filter((m) => m.getBoundingClientRect().width > 0).length,
    raw: text.includes("\\\\(") || text.includes("\\\\["), errors: window.__errors,
    height: document.documentElement.scrollHeight, wrapped: wrappedRows(), broken: brokenWords(),
    unshaded: unshadedTables(), pictures: [...document.images].filter((i) => !i.naturalWidth).map((i) => i.src),
    mathFont: [...document.fonts].filter((f) => f.family.includes("Latin Modern Math")).map((f) => f.status)}));
}, 300));
// A sample in columns whose rows take more lines than it has: a row wrapped.
function wrappedRows() {
  return [...document.querySelectorAll(".columns pre > code")].filter((code) => {
    const style = getComputedStyle(code);
    const height = code.clientHeight - parseFloat(style.paddingTop) - parseFloat(style.paddingBottom);
    const lines = code.textContent.replace(/\\n$/, "").split("\\n").length;
    return Math.round(height / parseFloat(style.lineHeight)) > lines;
  }).map((code) => code.textContent.slice(0, 40));
}
// A word of a table cell (a file name, a flag, a number) drawn on two lines.
function brokenWords() {
  const broken = [];
  for (const cell of document.querySelectorAll("article td, article th")) {
    const walker = document.createTreeWalker(cell, NodeFilter.SHOW_TEXT);
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      // in prose a line may end after a hyphen (comma-separated); a code span (a file, a flag) keeps it whole
      const words = node.parentElement.closest("code") ? /\\S+/g : /[^\\s-]+-?/g;
      for (const word of node.data.matchAll(words)) {
        const range = document.createRange();
        range.setStart(node, word.index);
        range.setEnd(node, word.index + word[0].length);
        if (new Set([...range.getClientRects()].map((r) => Math.round(r.top))).size > 1) broken.push(word[0]);
      }
    }
  }
  return broken;
}
// A table wider than its frame that does not scroll, or scrolls with no shade to say so.
function unshadedTables() {
  return [...document.querySelectorAll("article table")].filter((table) => {
    const frame = table.closest(".md-typeset__scrollwrap");
    if (!frame || frame.scrollWidth <= frame.clientWidth) return table.scrollWidth > table.parentElement.clientWidth;
    const style = getComputedStyle(frame);
    return style.overflowX !== "auto" || !style.backgroundImage.includes("gradient");
  }).map((table) => table.rows[0].textContent.trim().slice(0, 40));
}</script>"""


def chromium():
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium on the PATH (apt-get install chromium); the built HTML is checked without one above")


@pytest.mark.slow
def test_in_chromium_with_no_network_the_essay_math_is_drawn_and_no_script_throws(site, tmp_path):
    """The built site served on loopback only, each page loaded in headless Chromium with a probe: the math
    elements are laid out (not left as TeX), no script raises, no page is taller than 10,000 px at 1280 px
    wide, no sample in columns wraps a row, no table cell breaks a word, a table too wide for the page
    scrolls with a shade on the side it hides, every picture loads, and the essay pages load the math font."""
    import json
    import shutil
    import socket

    browser = chromium()
    served = tmp_path / "served"
    shutil.copytree(site, served)
    names = ["index.html", "essay/index.html", "essay-baselines/index.html", "api/index.html",
             "api/blocs-graph/index.html", "exercises/index.html", "performance/index.html", "training/index.html",
             "results/index.html", "tensorboard/index.html"]
    for name in names:
        path = served / name
        path.write_text(read(path).replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1",
                               "--directory", str(served)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        import time
        import urllib.request

        for _ in range(50):
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1)
                break
            except OSError:
                time.sleep(0.1)
        for name in names:
            profile = tmp_path / ("profile-" + name.replace("/", "-"))
            out = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                                  "--no-first-run", f"--user-data-dir={profile}", "--window-size=1280,900",
                                  "--virtual-time-budget=5000", "--dump-dom", f"http://127.0.0.1:{port}/{name}"],
                                 capture_output=True, text=True, timeout=180).stdout
            found = re.search(r'data-probe="([^"]*)"', out)
            assert found, f"{name}: the probe did not report"
            probe = json.loads(html.unescape(found.group(1)))
            assert probe["errors"] == [], (name, probe)
            assert not probe["raw"], f"{name} shows raw TeX"
            assert probe["drawn"] == probe["math"], (name, probe)
            assert probe["height"] <= 10_000, (name, probe)
            assert probe["wrapped"] == [], f"{name}: a sample in columns wraps its rows: {probe['wrapped']}"
            assert probe["broken"] == [], f"{name}: table cells break inside words: {probe['broken']}"
            assert probe["unshaded"] == [], f"{name}: a table hides columns with no sign: {probe['unshaded']}"
            assert probe["pictures"] == [], f"{name}: pictures that do not load: {probe['pictures']}"
            if name.startswith("essay"):
                assert probe["math"] > 30, (name, probe)
                # the site's math font (an OpenType MATH table: stretched braces, hats over their letters)
                assert probe["mathFont"] == ["loaded"], (name, probe["mathFont"])
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_a_formula_katex_cannot_parse_fails_the_build_in_one_line_naming_the_page():
    """KaTeX's JavaScript stack is left out: the page, the formula and what is wrong with it."""
    pytest.importorskip("markdown_katex")
    from mkdocs.exceptions import PluginError

    from docs_hooks import math as math_hook

    with pytest.raises(PluginError) as failure:
        math_hook.render(math_hook.katex_command(), r"\frac{1}{", False, "training.md")
    message = str(failure.value)
    assert "\n" not in message and "katex.js" not in message, message
    assert message.startswith("training.md: KaTeX could not render '\\\\frac{1}{': Unexpected end of input")


def test_katex_renders_a_formula_once_and_the_next_builds_read_it_from_the_cache(tmp_path, monkeypatch):
    """The cache holds what KaTeX gave, keyed by program, mode and source; a refused formula is not kept."""
    pytest.importorskip("markdown_katex")
    import subprocess

    from mkdocs.exceptions import PluginError

    from docs_hooks import math as math_hook

    monkeypatch.setattr(math_hook, "CACHE", tmp_path / "katex")
    command = math_hook.katex_command()
    first = math_hook.render(command, r"\hat{Q}_t", False, "essay.md")
    kept = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert first.startswith('<span class="math-inline"><span class="katex"><math') and len(kept) == 1

    def no_katex(*args, **kwargs):
        raise AssertionError("KaTeX was run for a formula the cache holds")

    monkeypatch.setattr(subprocess, "run", no_katex)
    assert math_hook.render(command, r"\hat{Q}_t", False, "essay.md") == first
    monkeypatch.undo()
    monkeypatch.setattr(math_hook, "CACHE", tmp_path / "katex")
    display = math_hook.render(command, r"\hat{Q}_t", True, "essay.md")  # another mode, another entry
    assert display.startswith('<div class="math-display">') and display != first
    with pytest.raises(PluginError):
        math_hook.render(command, r"\frac{1}{", False, "training.md")
    assert len([p for p in tmp_path.rglob("*") if p.is_file()]) == 2

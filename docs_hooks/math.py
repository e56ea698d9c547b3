"""MkDocs hook: the math of the pages is rendered when the site is built, so a reader needs no network and no
script to see it.

pymdownx.arithmatex (generic mode) leaves every formula as ``\\(...\\)`` in a ``span.arithmatex`` or
``\\[...\\]`` in a ``div.arithmatex``. This hook hands each one to KaTeX, whose command-line program ships
inside the ``markdown-katex`` wheel (a Python package of the docs extra: nothing to fetch at build time), and
puts KaTeX's MathML in its place. Chromium, Firefox and Safari draw MathML themselves, with no script; the
site's style sheet draws it in the math font the site carries (docs/fonts/), whose OpenType MATH table
stretches braces, centres hats over their letters and spaces a sum's limits. A formula KaTeX cannot parse
fails the build.

KaTeX is one short process per formula, and a build has hundreds of them, so what it gave is kept in
``.cache/katex/`` at the project's root (ignored by git; delete it at will): one file per formula, named by a
hash of the KaTeX program's name (its version), the mode and the source. A formula met again, in the same
build or a later one, is read from there.
"""
import hashlib
import html
import os
import platform
import re
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mkdocs.exceptions import PluginError

INLINE = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)
ANNOTATION = re.compile(r'<annotation encoding="application/x-tex">.*?</annotation>', re.S)
DISPLAY = re.compile(r'<div class="arithmatex">\\\[(.*?)\\\]</div>', re.S)
RAW_INLINE = re.compile(r"\\\((.*?)\\\)", re.S)
NAV_LABEL = re.compile(r'(<span class="md-ellipsis">)(.*?)(</span>)', re.S)
ATTRIBUTE = re.compile(r'((?:aria-label|title)=")([^"]*?\\\([^"]*)(")')


def katex_command():
    """The KaTeX program of the markdown-katex wheel for this machine. It is called directly: the package's
    own lookup first tries a ``katex`` of the PATH and ``npx`` on every formula, which is slow and may reach
    for the network."""
    try:
        import markdown_katex
    except ImportError as error:
        raise PluginError("the math of the pages needs markdown-katex: pip install -e '.[docs]'") from error
    machine = {"AMD64": "x86_64", "amd64": "x86_64"}.get(platform.machine(), platform.machine())
    programs = sorted((Path(markdown_katex.__file__).parent / "bin").glob(f"katex_*_{machine}-{platform.system()}*"))
    if not programs:
        raise PluginError(f"markdown-katex ships no KaTeX program for {platform.system()} on {machine}")
    return [str(programs[-1]), "--format", "mathml"]


CACHE = Path(__file__).resolve().parent.parent / ".cache" / "katex"
"""Where KaTeX's answers are kept between builds (see the module's text)."""


def render(command, tex, display, where):
    """One formula (its TeX source, HTML entities undone) as KaTeX's MathML, in the element arithmatex used."""
    source = html.unescape(tex).strip()
    tag, kind = ("div", "math-display") if display else ("span", "math-inline")
    return f'<{tag} class="{kind}">{mathml_of(command, source, display, where)}</{tag}>'


def mathml_of(command, source, display, where):
    """KaTeX's MathML for ``source``, from the cache when it holds it; a formula KaTeX refuses is not kept."""
    key = hashlib.sha256(repr((Path(command[0]).name, command[1:], display, source)).encode()).hexdigest()
    kept = CACHE / key[:2] / key
    try:
        return kept.read_text(encoding="utf-8")
    except OSError:
        pass
    result = subprocess.run(command + (["--display-mode"] if display else []), input=source,
                            capture_output=True, text=True, timeout=60)
    if result.returncode != 0:
        raise PluginError(f"{where}: KaTeX could not render {source!r}: {katex_reason(result.stderr)}")
    # KaTeX keeps the TeX source in an annotation; the site's search would index it, and show it, as text.
    mathml = ANNOTATION.sub("", result.stdout.strip())
    _keep(kept, mathml)
    return mathml


def _keep(path, text):
    """Write ``text`` to ``path`` whole or not at all (two builds at once may write the same formula); a cache
    that cannot be written (a read-only checkout) is no error: the formula is rendered again next time."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", encoding="utf-8", dir=path.parent, delete=False) as out:
            try:
                out.write(text)
            except OSError:
                os.unlink(out.name)
                raise
        os.replace(out.name, path)
    except OSError:
        pass


def katex_reason(stderr):
    """The line of KaTeX's error output that says what is wrong (its ``ParseError: ...``), without the
    JavaScript stack around it."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    said = next((line for line in lines if "Error:" in line), lines[0] if lines else "no message")
    return said.split("KaTeX parse error: ", 1)[-1]


def on_page_content(html_text, page, config, files):
    found = [(m, True) for m in DISPLAY.finditer(html_text)] + [(m, False) for m in INLINE.finditer(html_text)]
    if not found:
        return html_text
    command = katex_command()
    with ThreadPoolExecutor(2) as pool:  # one short process per formula; two at a time
        rendered = list(pool.map(lambda item: render(command, item[0].group(1), item[1], page.file.src_uri),
                                 found))
    out, last = [], 0
    for (match, _), text in sorted(zip(found, rendered), key=lambda pair: pair[0][0].start()):
        out += [html_text[last:match.start()], text]
        last = match.end()
    return "".join(out + [html_text[last:]])


def as_text(tex):
    """A formula as plain text, for an attribute: ``s_{t+1}`` becomes ``st+1``, as the search index has it."""
    return re.sub(r"\\[A-Za-z]+\s*|[{}_^]", "", tex)


def on_post_page(output, page, config):
    if "\\(" not in output:
        return output
    command = katex_command()

    def nav(match):
        if "\\(" not in match.group(2):
            return match.group(0)
        label = RAW_INLINE.sub(lambda m: render(command, m.group(1), False, page.file.src_uri), match.group(2))
        return match.group(1) + label + match.group(3)

    output = NAV_LABEL.sub(nav, output)
    return ATTRIBUTE.sub(lambda m: m.group(1) + RAW_INLINE.sub(lambda f: as_text(f.group(1)), m.group(2)) + m.group(3),
                         output)

"""MkDocs hook: the Sphinx roles of the docstrings (``:func:`name```, ``:mod:`blocs.policy```...) become links
to the API reference, or plain code where the name is not on the site.

mkdocstrings reads the docstrings as Google style, which has no roles, so ``:mod:`blocs.policy``` arrives
as the text ``:mod:`` before a code span. This hook drops the role and hands the name to autorefs (as an
optional reference: resolved to a link when the object is rendered somewhere, left as code otherwise). A
``~`` before the name shows its last part only, as in Sphinx. A name without dots is looked up among the
objects of the same page, nearest first.
"""
import re

ROLE = re.compile(r":(?:mod|func|class|data|meth|attr|exc|obj):<code>(~?)([\w.]+)</code>")
HEADING = re.compile(r'<h\d id="([\w.]+)" class="doc doc-heading"')


def on_page_content(html_text, page, config, files):
    headings = [(m.start(), m.group(1)) for m in HEADING.finditer(html_text)]

    def identifier(name, position):
        if "." in name:
            return name
        before = [ident for start, ident in headings if start < position]
        near = before[-1] if before else ""
        candidates = [ident for _, ident in headings if ident.endswith("." + name)]
        if not candidates:
            return None
        # the candidate that shares the longest dotted prefix with the object whose docstring names it
        return max(candidates, key=lambda ident: len(_common(ident, near)))

    def replace(match):
        short, name = match.group(1), match.group(2)
        shown = name.rsplit(".", 1)[-1] if short else name  # Sphinx's ~: the last part of the name only
        target = identifier(name, match.start())
        if target is None:
            return f"<code>{shown}</code>"
        return f'<autoref identifier="{target}" optional><code>{shown}</code></autoref>'

    return ROLE.sub(replace, html_text)


def _common(a, b):
    out = []
    for x, y in zip(a.split("."), b.split(".")):
        if x != y:
            break
        out.append(x)
    return out

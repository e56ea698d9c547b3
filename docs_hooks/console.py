"""MkDocs hook: a console sample laid out in columns (the benchmark's tables, ``make train``'s epoch rows) keeps
its columns: its block gets the class ``columns``, which the site's style sheet does not wrap (it scrolls
sideways instead). Every other block wraps at the width of the page, as prose-like samples and source
listings read best.

A block is in columns when at least :data:`MIN_ROWS` of its lines hold at least :data:`MIN_GAPS` gaps of two
or more spaces between words: the shape of a table printed with padded columns. Only blocks with no language
(console output, commands) are looked at; a source listing wraps, with its line numbers inline.
"""
import html
import re

MIN_ROWS = 3
MIN_GAPS = 2
BLOCK = re.compile(r'<div class="highlight"><pre><span></span><code>(.*?)</code></pre></div>', re.S)
GAP = re.compile(r"\S {2,}(?=\S)")


def in_columns(text):
    """Whether a block's text (tags dropped, entities undone) is a table of padded columns."""
    rows = [line for line in text.splitlines() if len(GAP.findall(line)) >= MIN_GAPS]
    return len(rows) >= MIN_ROWS


def on_page_content(html_text, page, config, files):
    def mark(match):
        text = html.unescape(re.sub(r"<[^>]+>", "", match.group(1)))
        if not in_columns(text):
            return match.group(0)
        return match.group(0).replace('<div class="highlight">', '<div class="highlight columns">', 1)

    return BLOCK.sub(mark, html_text)

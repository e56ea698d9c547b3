"""The site's math font: the browser lays the pages' MathML out with the OpenType MATH table of the font it
draws it in, so the site carries one (Latin Modern Math, docs/fonts/), with its licence beside it, and its
style sheet declares it and draws every ``math`` element in it."""
import glob
import os
import re

FONT = "fonts/latinmodern-math.woff2"
FAMILY = "Latin Modern Math"


def test_the_math_font_and_its_licence_are_in_the_built_site(site):
    with open(site / FONT, "rb") as f:
        assert f.read(4) == b"wOF2", "the math font is not a WOFF2 file"
    for name in ("GUST-FONT-LICENSE.txt", "README-Latin-Modern-Math.txt", "README.txt"):
        assert (site / "fonts" / name).is_file(), f"the built site has no fonts/{name} beside the font"
    with open(site / "fonts" / "README.txt", encoding="utf-8") as f:
        note = f.read()
    assert "GUST Font License" in note and "fonts-lmodern" in note


def test_the_style_sheet_declares_the_font_and_draws_the_math_in_it(site):
    css_path = site / "stylesheets" / "extra.css"
    with open(css_path, encoding="utf-8") as f:
        css = f.read()
    faces = re.findall(r"@font-face\s*\{([^}]*)\}", css)
    face = next(face for face in faces if FAMILY in face)
    url = re.search(r'src:\s*url\("?([^")]+)"?\)\s*format\("woff2"\)', face).group(1)
    assert not re.match(r"([a-z]+:)?//", url), f"the math font is loaded from the network: {url}"
    assert os.path.normpath(os.path.join(css_path.parent, url)) == os.path.normpath(site / FONT)
    rule = re.search(r"(?:^|\})\s*math\s*\{([^}]*)\}", css)
    assert rule and re.search(r'font-family:\s*"%s"' % FAMILY, rule.group(1)), "math is not drawn in the font"
    # every page with a formula loads that style sheet
    with_math = 0
    for path in glob.glob(os.path.join(str(site), "**", "*.html"), recursive=True):
        with open(path, encoding="utf-8") as f:
            page = f.read()
        if "<math" in page:
            with_math += 1
            sheets = [os.path.normpath(os.path.join(os.path.dirname(path), href))
                      for href in re.findall(r'<link rel="stylesheet" href="([^"]+)"', page)]
            assert os.path.normpath(css_path) in sheets, f"{path} has formulas but not the math font's style sheet"
    assert with_math >= 3

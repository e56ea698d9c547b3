"""MkDocs hook: a source listing of the project's own version of an exercise's part is an answer, so it is
kept folded, under a summary that says which exercise it solves.

mkdocstrings renders a function's source in a ``details.mkdocstrings-source`` block after the function's
heading. For the functions of :data:`SOLUTIONS`, this hook gives the block the class ``solution`` in place
of ``mkdocstrings-source`` (the essay page's script opens only the latter), drops any ``open`` attribute and
names the exercise in the summary; the site's search does not index it. tests/pages/test_docs.py checks the
built site: no line of these functions' bodies is shown anywhere outside such a block.
"""
import re

# The exercises of docs/exercises.md, by number, and the functions of the project that solve each one.
EXERCISES = {1: "returns", 2: "batching", 3: "loss", 4: "placeholders", 5: "optimizer", 6: "policy",
             7: "collector"}
SOLUTIONS = {
    "blocs.returns.reward_to_go": 1,
    "agents.reference.numpy_parts.returns": 1,
    "blocs.batch.pad_trajectories": 2,
    "agents.reference.numpy_parts.batching": 2,
    "blocs.loss.pseudo_loss": 3,
    "agents.reference.parts.loss": 3,
    "blocs.placeholders.make_inputs": 4,
    "agents.reference.parts.placeholders": 4,
    "blocs.optimizer.adam_train_op": 5,
    "agents.reference.parts.optimizer": 5,
    "blocs.policy.categorical_policy": 6,
    "blocs.policy.categorical_logp": 6,
    "agents.reference.parts.policy": 6,
    "blocs.collector.Collector.collect": 7,
    "agents.reference.numpy_parts.Collector.collect": 7,
}

HEADING = re.compile(r'<h\d id="([\w.]+)" class="doc doc-heading"')
LISTING = re.compile(r'<details class="mkdocstrings-source"[^>]*>\s*<summary>(.*?)</summary>', re.S)


def summary(number, where):
    return (f"Solution to exercise {number} ({EXERCISES[number]}): open it after you have tried. "
            f"{where}")


def on_page_content(html_text, page, config, files):
    headings = [(m.start(), m.group(1)) for m in HEADING.finditer(html_text)]

    def relabel(match):
        owner = None
        for start, name in headings:
            if start > match.start():
                break
            owner = name
        number = SOLUTIONS.get(owner)
        if number is None:
            return match.group(0)
        # data-search-exclude: the theme's search leaves the block out of its index (and so of its results).
        return f'<details class="solution" data-search-exclude><summary>{summary(number, match.group(1))}</summary>'

    return LISTING.sub(relabel, html_text)

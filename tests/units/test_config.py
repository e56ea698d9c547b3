"""Config validation, JSON round trip, presets."""
import json

import pytest

from blocs.config import Config, field_names
from blocs.errors import ConfigError
from experiments.presets import PRESETS


def test_json_round_trip_is_exact():
    config = Config(hidden_sizes=(32, 16), lr=3e-3, gamma=0.99, reward_to_go=False, seed=4)
    again = Config.from_json(config.to_json())
    assert again == config
    assert isinstance(again.hidden_sizes, tuple)


@pytest.mark.parametrize("field, value, words", [
    ("lr", 0.0, "invalid lr=0.0: must be > 0"),
    ("lr", float("nan"), "invalid lr=nan"),
    ("gamma", 0.0, "must be in (0, 1]"),
    ("gamma", 1.01, "must be in (0, 1]"),
    ("batch_size", 0, "invalid batch_size=0: must be >= 1"),
    ("num_envs", 0, "invalid num_envs=0"),
    ("hidden_sizes", (), "at least one layer"),
    ("hidden_sizes", (8, 0), "each >= 1"),
    ("activation", "swish", "one of tanh, relu"),
    ("epochs", 2.5, "must be of type int"),
    ("reward_to_go", 1, "must be of type bool"),
    ("seed", -1, "invalid seed=-1"),
    ("name", "a/b", "without '/'"),
])
def test_invalid_values_name_field_value_and_range(field, value, words):
    with pytest.raises(ConfigError) as info:
        Config(**{field: value})
    assert words in str(info.value)
    assert field in str(info.value)


def test_from_dict_refuses_unknown_and_missing_fields():
    data = Config().to_dict()
    with pytest.raises(ConfigError, match="unknown config field.*bogus"):
        Config.from_dict({**data, "bogus": 1})
    del data["lr"]
    with pytest.raises(ConfigError, match="missing field.*lr"):
        Config.from_dict(data)
    with pytest.raises(ConfigError, match="not valid JSON"):
        Config.from_json('{"lr": ')


def test_every_field_is_documented_and_in_the_markdown_table():
    table = Config().markdown_table()
    for name, _, doc in Config().describe():
        assert doc, f"field {name} has no docstring"
        assert f"| {name} |" in table
    assert len(Config().describe()) == len(field_names())


def test_the_markdown_table_renders_one_row_of_three_cells_per_field():
    """As TensorBoard's Text dashboard renders it: a ``|`` inside a description (pi(a_t|s_t)) stays in its cell."""
    import html
    import re

    from tensorboard import plugin_util

    rendered = plugin_util.markdown_to_safe_html(Config().markdown_table())
    rows = re.findall(r"<tr>(.*?)</tr>", rendered, flags=re.S)[1:]
    assert len(rows) == len(field_names())
    docs = dict((name, doc) for name, _, doc in Config().describe())
    assert any("|" in doc for doc in docs.values()), "no description holds a '|' any more: test another way"
    for row in rows:
        cells = [html.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<td>(.*?)</td>", row, flags=re.S)]
        assert len(cells) == 3, row
        assert cells[2] == docs[cells[0]].replace("`", "")


def test_replace_validates_and_refuses_unknown_fields():
    with pytest.raises(ConfigError, match="gamma"):
        Config().replace(gamma=2.0)
    with pytest.raises(ConfigError, match="unknown config field"):
        Config().replace(learning_rate=1.0)


def test_presets_are_valid_and_essay_cartpole_is_algorithm_2():
    for name, preset in PRESETS.items():
        assert preset.name == name
        assert Config.from_json(preset.to_json()) == preset
    essay = PRESETS["essay-cartpole"]
    assert (essay.env_id, essay.batch_size, essay.epochs, essay.gamma, essay.reward_to_go, essay.activation) == \
        ("CartPole-v0", 5000, 50, 1.0, True, "tanh")
    json.loads(essay.to_json())

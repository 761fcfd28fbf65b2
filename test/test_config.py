"""Parameter files and their validation."""

import math

import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st

from conftest import CONFIG_DIR, examples
from sample_consensus.config import KEYS, from_mapping, load_config
from sample_consensus.errors import InputError

VALID = dict(
    agents=5,
    dimensions=2,
    hmax=1.0,
    lambda_min=0.5,
    lambda_max=8.0,
    switch_every=3,
    steps=10,
    seed=1,
)


def test_shipped_examples_load_with_the_papers_values():
    one = load_config(CONFIG_DIR / "example1.yaml")
    assert (one.hmax, one.lambda_min, one.lambda_max, one.switch_every) == (3.0, 0.3, 6.0, 50)
    assert one.topologies_from_file().shape == (4, one.agents, one.agents)
    two = load_config(CONFIG_DIR / "example2.yaml")
    assert (two.agents, two.hmax, two.lambda_min, two.lambda_max, two.switch_every) == (
        100,
        1.0,
        5.0,
        60.0,
        50,
    )
    assert two.topologies_from_file() is None


def test_overrides_replace_file_values():
    config = load_config(CONFIG_DIR / "example1.yaml", steps=7, seed=None)
    assert config.steps == 7 and config.seed == 1


def test_integer_hmax_is_accepted_as_seconds():
    assert from_mapping({**VALID, "hmax": 2}).hmax == 2.0


@pytest.mark.parametrize("change, fragment", [
    ({"agents": 1}, "agents: must be >= 2 (got 1)"),
    ({"dimensions": 4}, "dimensions: must be in 1..3 (got 4)"),
    ({"dimensions": 0}, "dimensions: must be in 1..3"),
    ({"hmax": 0.0}, "hmax: must be > 0.0"),
    ({"hmax": -2.0}, "hmax: must be > 0.0"),
    ({"lambda_min": 9.0}, "lambda_min must be <= lambda_max"),
    ({"lambda_max": float("nan")}, "lambda_max: must be finite"),
    ({"agents": 2.5}, "agents: must be an integer"),
    ({"agents": True}, "agents: must be an integer"),
    ({"hmax": "1"}, "hmax: must be a number"),
    ({"seed": -1}, "seed: must be"),
    ({"colour": "red"}, "colour: unknown key"),
    ({"gain": [1.0]}, "gain: must be empty or"),
    ({"topology_file": 3}, "topology_file: must be a path string"),
    ({"hmax": 1e-9}, "at least 2 ns"),
    # found by hypothesis: hmax in nanoseconds overflowed to infinity (OverflowError)
    ({"hmax": 1.797693134862316e299}, "steps x hmax: at most"),
    ({"hmax": 2e7, "steps": 10}, "steps x hmax: at most"),
    # uniform(-1e308, 1e308) overflowed (OverflowError); 1e200 m made every state unsendable
    ({"initial_position_spread": 1e308}, "initial_position_spread: must be <="),
    ({"initial_velocity_spread": 1e200}, "initial_velocity_spread: must be <="),
])
def test_bad_values_name_key_value_and_rule(change, fragment):
    with pytest.raises(
        InputError, match=fragment.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")
    ):
        from_mapping({**VALID, **change})


def test_missing_key_is_named():
    values = dict(VALID)
    del values["lambda_min"]
    with pytest.raises(InputError, match="lambda_min: required key is missing"):
        from_mapping(values)


def test_file_layout_errors(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text(yaml.safe_dump(VALID))
    with pytest.raises(InputError, match=r"'/\*\*' section"):
        load_config(flat)
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**: [unclosed\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_config(broken)
    with pytest.raises(InputError, match="cannot read"):
        load_config(tmp_path / "absent.yaml")


def test_relative_topology_file_resolves_against_the_config_folder(tmp_path):
    (tmp_path / "t.yaml").write_text("topologies:\n  - [[0, 1], [1, 0]]\n")
    path = tmp_path / "c.yaml"
    path.write_text(
        yaml.safe_dump(
            {"/**": {"ros__parameters": {**VALID, "agents": 2, "topology_file": "t.yaml"}}}
        )
    )
    config = load_config(path)
    assert config.topologies_from_file().shape == (1, 2, 2)
    assert config.parameters()["topology_file"] == str((tmp_path / "t.yaml").resolve())


values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=3),
)


@settings(max_examples=examples(300))
@given(st.dictionaries(st.sampled_from(KEYS + ("extra",)), values))
@example(changes={"hmax": 1.797693134862316e299})
def test_any_mapping_gives_a_config_or_input_error(changes):
    try:
        config = from_mapping({**VALID, **changes})
    except InputError:
        return
    assert config.agents >= 2 and 1 <= config.dimensions <= 3
    assert math.isfinite(config.hmax) and config.hmax > 0
    assert 0 < config.lambda_min <= config.lambda_max

"""Scene specs: the fast reader (`flows.config._plain_spec`) gives exactly the reference's spec (Hydra's structured
merge), down to int-vs-float (keys hash the JSON), or leaves the file to the reference."""

from __future__ import annotations

import json

import pytest

import flows.config as fc
from singer_core.errors import ConfigError
from tasks.store import to_jsonable


def _same(a, b) -> bool:
    return json.dumps(to_jsonable(a), sort_keys=True) == json.dumps(to_jsonable(b), sort_keys=True)


@pytest.mark.parametrize("name", fc.scene_names())
def test_shipped_scenes_read_fast_and_equal_the_reference(name):
    path = fc.CONF_DIR / "scene" / f"{name}.yaml"
    fast = fc._plain_spec(str(path))
    assert fast is not None, f"{name}.yaml fell back to the structured merge"
    assert _same(fast, fc.structured_scene_spec(path))


BASE = "name: t\nkind: indoor\nsize: [6, 5, 3]\n"
CASES = {
    "ints become floats": BASE + "opacity: 0.5\nobjects:\n  - {label: box, shape: box, position: [1, 0, 0]}\n",
    "exponent float": BASE + "color_jitter: 1e-2\n",
    "null optional": BASE + "objects:\n  - {label: chair, template: office_chair, color: null}\n",
    "string number": BASE + "opacity: '0.5'\n",
    "int where a string goes": BASE + "floor_texture: 7\n",
    "interpolation": BASE + "bounds_margin: ${size.0}\n",
}


@pytest.mark.parametrize("case", CASES)
def test_tricky_values_read_fast_only_when_the_result_is_the_reference(case, tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(CASES[case])
    fast = fc._plain_spec(str(path))
    try:
        ref = fc.structured_scene_spec(path)
    except ConfigError:
        assert fast is None
        return
    assert fast is None or _same(fast, ref)


@pytest.mark.parametrize("text", [BASE + "sizee: [1, 2, 3]\n", BASE + "kind: indoor\n", BASE + "opacity: 2.0\n",
                                  BASE + "objects:\n  - {label: box, shape: box, size: 1}\n"])
def test_bad_specs_are_left_to_the_reference_and_its_message(text, tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(text)
    assert fc._plain_spec(str(path)) is None
    with pytest.raises(ConfigError):
        fc.structured_scene_spec(path)


def test_fast_cases_cover_both_outcomes(tmp_path):
    """The tricky cases above exercise both branches: some read fast, some defer."""
    outcomes = set()
    for i, text in enumerate(CASES.values()):
        path = tmp_path / f"{i}.yaml"
        path.write_text(text)
        outcomes.add(fc._plain_spec(str(path)) is None)
    assert outcomes == {True, False}

"""Impossible settings are user mistakes naming the option."""

from __future__ import annotations

import pytest

from ramvsnet.errors import InputError
from ramvsnet.synth.config import SynthConfig


@pytest.mark.parametrize(("kwargs", "option"), [
    ({"views": 1}, "--views"), ({"views": 2.5}, "--views"), ({"height": 8}, "--height"), ({"width": 0}, "--width"),
    ({"lightings": 0}, "--lightings"), ({"seed": -1}, "--seed"), ({"depth_num": 1}, "--depth-num"),
    ({"noise_sigma": -0.1}, "--noise"), ({"views": 1000, "height": 8192, "width": 8192}, "--views"),
])
def test_invalid_settings_raise_input_error(kwargs: dict, option: str) -> None:
    with pytest.raises(InputError) as error:
        SynthConfig(**kwargs).validate()
    assert error.value.source == option
    assert "\n" not in str(error.value)


def test_defaults_are_dtu_like() -> None:
    config = SynthConfig()
    config.validate()
    assert (config.views, config.height, config.width, config.lightings, config.default_lighting) == (49, 512, 640,
                                                                                                       7, 3)

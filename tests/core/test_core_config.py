"""core.config.check_known_options: a backend's unknown keyword option is one ConfigError naming it."""

from __future__ import annotations

import pytest

from llm_handover.errors import ConfigError


def test_backend_options_name_the_unknown_key_and_the_known_ones():
    from llm_handover.perception.instances import InstanceConfig
    from llm_handover.perception.object_segmentation import DepthConfig

    for cls, what in ((InstanceConfig, "instance-segmentation"), (DepthConfig, "depth-segmenter")):
        with pytest.raises(ConfigError, match=rf"^unknown {what} option\(s\) \['bogus'\]; known: \["):
            cls.from_kwargs(bogus=1)
    assert DepthConfig.from_kwargs(seed=3).seed == 3

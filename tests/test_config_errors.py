"""fitsmc.config.errors: a message stays one line per problem whatever the user's key holds."""

import pytest

from fitsmc.config import ConfigError, parse_config


@pytest.mark.parametrize("key", ["\x85", "a\nb", "x\u2028y", "\x1c"])
def test_a_key_with_a_line_break_is_escaped(key):
    with pytest.raises(ConfigError) as ei:
        parse_config({"arm": {key: 0.0}})
    msg = str(ei.value)
    assert len(msg.splitlines()) == 1, msg
    assert msg == f"config: arm.{key!r}: unknown key (not allowed) (got 0.0)"

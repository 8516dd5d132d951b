"""The message definitions vtr writes come from rosbags' ROS 2 Humble typestore, generated, not
copied into vtr's code (issue 27)."""

import re
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from vtr_cli.commands.export_mcap import EXPORT_MSGDEFS
from vtr_cli.logs import messages

PACKAGE = Path(messages.__file__).parents[1]


def test_every_definition_written_is_the_typestores_generated_one():
    store = get_typestore(Stores.ROS2_HUMBLE)
    written = {**messages.MSGDEFS, **EXPORT_MSGDEFS}
    assert len(written) == 12  # 7 log types and 5 export types
    for name, text in written.items():
        assert text == store.generate_msgdef(name, ros_version=2)[0], name


def test_no_message_definition_text_is_in_vtrs_code():
    """ros2msg text in a string literal: a field line of a ROS type ("std_msgs/Header
    header", "float64 x") or the separator before a dependency ("MSG: pkg/Name")."""
    field = re.compile(r"""["'](?:[^"'\n]*\\n)?(?:std_msgs/Header header|float64 x\\n"""
                       r"""|builtin_interfaces/Time stamp|uint32 nanosec)""")
    separator = re.compile(r"MSG: \{|[\"']MSG: [a-z_]+/")
    found = [f"{p.relative_to(PACKAGE)}: {m.group(0)}" for p in sorted(PACKAGE.rglob("*.py"))
             for m in (*field.finditer(p.read_text()), *separator.finditer(p.read_text()))]
    assert found == []

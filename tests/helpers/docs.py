"""docs/FORMAT.md read as data: a section's tables, the names they document."""

import re

from tests.helpers.paths import REPO

FORMAT = (REPO / "docs" / "FORMAT.md").read_text()
NAME = re.compile(r"`([a-zA-Z_][a-zA-Z0-9_]*)`")


def section(title: str) -> str:
    """The text of FORMAT.md's ``## `title` ...`` section, up to the next ``## ``."""
    m = re.search(rf"^## `{re.escape(title)}`.*?$(.*?)(?=^## |\Z)", FORMAT, re.M | re.S)
    assert m, f"FORMAT.md has no section for {title}"
    return m.group(1)


def table_rows(text: str) -> dict[str, str]:
    """First-column names of a section's tables -> the rest of their row."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or not line.lstrip().startswith("|") or set(cells[0]) <= set("-: "):
            continue
        for name in NAME.findall(cells[0]):
            rows[name] = " | ".join(cells[1:])
    return rows


def documented(title: str) -> dict[str, str]:
    rows = table_rows(section(title))
    assert rows, f"FORMAT.md's {title} section has no table"
    return rows


def summary_records() -> dict[str, dict]:
    """The nested objects of the summary model (``controller``, ``learned_from``, ...) and their
    fields, found by walking the model, so that a record added to it is checked here too."""
    from vtr_cli.store.trials import SUMMARY_FIELDS, SUMMARY_FIGURES, SUMMARY_OPTIONAL
    from vtr_cli.validation import Record

    model = {**SUMMARY_FIELDS, **SUMMARY_OPTIONAL, **SUMMARY_FIGURES}
    return {k: kind.fields for k, kind in model.items() if isinstance(kind, Record)}

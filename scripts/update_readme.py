"""Regenerate the generated tables of README.md: the problem-file reference (from
fishocp.spec.schema.SCHEMA) and the CSV files' columns with units (fishocp.results.runs.COLUMN_UNITS)."""
from pathlib import Path

from fishocp.spec.schema import schema_markdown
from fishocp.results.runs import columns_markdown

readme = Path(__file__).resolve().parents[1] / "README.md"
text = readme.read_text(encoding="utf-8")
for name, table in (("keys", schema_markdown()), ("files", columns_markdown())):
    begin, end = f"<!-- {name}:begin -->\n", f"<!-- {name}:end -->\n"
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    text = head + begin + table + end + tail
readme.write_text(text, encoding="utf-8")

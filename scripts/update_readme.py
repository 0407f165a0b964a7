"""Regenerate the problem-file reference in README.md from fishocp.problem.SCHEMA."""
from pathlib import Path

from fishocp.problem import schema_markdown

BEGIN, END = "<!-- keys:begin -->\n", "<!-- keys:end -->\n"
readme = Path(__file__).resolve().parents[1] / "README.md"
text = readme.read_text(encoding="utf-8")
head, rest = text.split(BEGIN)
_, tail = rest.split(END)
readme.write_text(head + BEGIN + schema_markdown() + END + tail, encoding="utf-8")

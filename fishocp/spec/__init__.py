"""The problem: its typed form, its YAML loader and schema, the tank's constraints."""

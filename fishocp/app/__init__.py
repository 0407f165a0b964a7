"""The planner in a browser: a page and an HTTP API over the public API."""

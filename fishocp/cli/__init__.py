"""The command line and its supervisor."""

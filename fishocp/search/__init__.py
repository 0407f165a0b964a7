"""Deciding a problem: the search, the certificate, the run-up, the suggestion, the pipeline."""

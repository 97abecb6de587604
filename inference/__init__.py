"""Fitting engines, diagnostics, comparison, reports and the janssen command line."""

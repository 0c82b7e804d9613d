"""Reports of verification results: JSON document, JUnit XML, Markdown, HTML and figures.

Each module turns a :class:`odocov.verify.VerifyResult` into text or PNG bytes and
leaves writing files to the caller (the CLI). Only :mod:`odocov.report.plots`
imports matplotlib, inside its functions.
"""

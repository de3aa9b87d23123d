"""Defaults the command line shows in its help, in a module that imports nothing, so that
parsing a command line (``longreach --help``, shell completion) costs no pandas or scipy."""

DELTA_BIC = 10.0  # diagnose: add an effect while it lowers BIC by this much
CV_FOLDS = 5  # diagnose: cross-validation folds (whole lengths held out)

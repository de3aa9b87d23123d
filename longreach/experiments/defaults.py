"""Names and defaults the command line shows in its help, in a module that imports nothing,
so that parsing a command line (``longreach --help``, shell completion) costs no pandas or
scipy. The modules that use them import them from here."""

FORMATS = ("converted", "natnet", "motive")  # importers: the trajectory log formats
DEFAULT_MIN_POINTS = 20  # tube: fewest usable samples a trial (or a file) may have

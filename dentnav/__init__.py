"""dentnav: the command-line front end of the ``planning``, ``navigation`` and ``robot``
packages."""

__version__ = "0.1.0"

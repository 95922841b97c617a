"""Sub-commands of ``hydro``: one module each, with ``add_parser`` and ``run``."""

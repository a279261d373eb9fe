"""The ``trajwp`` command line."""

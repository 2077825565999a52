"""The ``testbed`` command line, one module per command group (``main`` is the app): each
command parses its options, makes one library call and prints. Nothing imports this package."""

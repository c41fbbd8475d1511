"""The ``octool`` command: one module per subcommand, each a thin click shell."""

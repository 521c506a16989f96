"""The ``suction`` command: thin typer commands over the library."""

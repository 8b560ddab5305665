"""The thesis's experiment on the virtual cell: the harness, its plans, its report (`rtctl demo`)."""

"""The harness's commands, one module per command (NAME, HELP, add_arguments, run)."""

"""What every layer of tiremu shares and that depends on no other part of it: the version,
the exit statuses and the errors that end a command, the output-file policy, and
how python-can is imported."""

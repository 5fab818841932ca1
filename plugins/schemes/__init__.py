"""Built-in robust schemes."""

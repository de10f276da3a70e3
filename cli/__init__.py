"""ovrecon's command line: a click group whose commands register through entry points."""

"""Command-line front ends (installed as the package `ndiv_cli`): parse, call the packages, print."""

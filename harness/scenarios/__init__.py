"""Scenarios bundled with the package, one per case of the reference paper (package data)."""

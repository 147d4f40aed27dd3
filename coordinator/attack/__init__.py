"""Malicious data: the attacker process, its launch, and the audit of an attacked run."""

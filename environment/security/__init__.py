"""Security of a run: the run's certificate authority and certificates (pki), and the
Zenoh access-control rules that confine each certificate (acl).

Imports cryptography (lazily) and swarm.environment.errors only.
"""

__all__ = ["acl", "pki"]

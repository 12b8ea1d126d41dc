"""Is a run log complete and unaltered? Its digest recomputed, and its signature checked.

The recorder writes a running SHA-256 over the log's metadata and messages into
the ``/summary`` record (``swarm.environment.log.digest``); a secure run's environment
also signs it. :func:`verify_log` reads the file again and says whether every
byte it covers is still there and as written. Imports no Zenoh.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass

from swarm.environment.log.digest import SUMMARY, LogDigest
from swarm.orchestrator.analysis.logread import TornLogWarning, iter_messages, read_metadata

VERIFIED, ALTERED, INCOMPLETE, UNSEALED = "verified", "altered", "incomplete", "unsealed"


@dataclass(frozen=True)
class Verdict:
    status: str  # VERIFIED, ALTERED, INCOMPLETE (torn: no summary), UNSEALED (no digest: old log)
    text: str  # one line for people
    messages: int = 0
    signed: bool = False  # the summary carries a signature
    signature_checked: bool = False  # and it was checked against the authority given

    @property
    def ok(self) -> bool | None:
        """True verified, False altered or incomplete, None nothing to check (an old log)."""
        return {VERIFIED: True, UNSEALED: None}.get(self.status, False)


class Seal:
    """What a pass over a log gathers to judge it: the digest of every message before the
    ``/summary``, the raw summaries, and how many messages came after the first one."""

    def __init__(self) -> None:
        self.digest = LogDigest()
        self.summaries: list[bytes] = []
        self.after = 0
        self.readable = True  # False once a message came decoded: its bytes are unknown

    def add(self, topic: str, log_time_ns: int, data) -> None:
        if not isinstance(data, bytes | bytearray):
            self.readable = False
        elif topic == SUMMARY:
            self.summaries.append(bytes(data))
        elif self.summaries:
            self.after += 1
        else:
            self.digest.message(topic, log_time_ns, data)


def verify_log(path: str | os.PathLike, ca: str | os.PathLike | None = None) -> Verdict:
    """Recompute ``path``'s digest; with ``ca`` (a run's ``ca.pem``) check its signature too.

    Raises LogError for a file that is no run log at all.
    """
    seal = Seal()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TornLogWarning)
        for msg in iter_messages(path, decode=False):
            seal.add(msg.topic, msg.log_time_ns, msg.data)
    torn = any(issubclass(w.category, TornLogWarning) for w in caught)
    return judge(path, seal, read_metadata(path), torn, ca)


def judge(path, seal: Seal, metadata: dict, torn: bool, ca=None) -> Verdict:
    """The verdict on a log from what a pass over it gathered (``seal``) and its metadata."""
    name = os.fspath(path)
    digest, summaries, after = seal.digest, seal.summaries, seal.after
    if not summaries:
        why = (
            "torn: its run was killed; `swarm log recover` rewrites what is left as a valid file"
            if torn
            else "its run never ended: a killed run's log, recovered?"
        )
        return Verdict(INCOMPLETE, f"{name} is incomplete: no /summary ({why})", digest.count)
    try:
        summary = json.loads(summaries[-1])
    except ValueError:
        return Verdict(ALTERED, f"{name}: its /summary is not JSON", digest.count)
    sealed = summary.get("digest") if isinstance(summary, dict) else None
    if not isinstance(sealed, dict):
        return Verdict(UNSEALED, f"{name} carries no digest (written by an older swarm)")
    covered = sealed.get("metadata", [])
    problems = []
    if not seal.readable:
        problems.append("it was read decoded, so its bytes cannot be checked")
    if len(summaries) > 1 or after:
        problems.append(f"{len(summaries)} /summary records and {after} messages after the first")
    if not isinstance(covered, list) or sorted(covered) != sorted(metadata):
        problems.append(f"metadata records {sorted(metadata)}, the digest covers {covered}")
    for key in sorted(metadata):
        digest.metadata(key, metadata[key])
    if sealed.get("messages") != digest.count:
        problems.append(f"{digest.count} messages, the digest covers {sealed.get('messages')}")
    if sealed.get("sha256") != digest.hexdigest():
        problems.append("the digest does not match its content")
    signature = summary.get("signature")
    signed = isinstance(signature, dict)
    if problems:
        text = f"{name} was altered: " + "; ".join(problems)
        return Verdict(ALTERED, text, digest.count, signed)
    if signed and ca is not None:
        from swarm.environment.errors import PkiError
        from swarm.environment.security import pki

        try:
            pki.verify(bytes.fromhex(sealed["sha256"]), signature, ca)
        except PkiError as err:
            return Verdict(ALTERED, f"{name}: {err}", digest.count, True, True)
        how = f"and signed by the run's environment ({ca})"
        return Verdict(
            VERIFIED, f"{name} is complete and unaltered, {how}", digest.count, True, True
        )
    note = "; it is signed: pass --pki DIR to check the signature" if signed else " (not signed)"
    return Verdict(VERIFIED, f"{name} is complete and unaltered{note}", digest.count, signed)

"""Is a run log complete and unaltered, and signed? Its digest recomputed, its signature checked.

The recorder writes a running SHA-256 over the log's metadata and messages into
the ``/summary`` record (``swarm.environment.log.digest``); a secure run's environment
also signs it, and says so in its ``run`` metadata (``signed``), which the digest
covers: a log stripped of its signature no longer matches. :func:`verify_log` reads
the file again and says whether every byte it covers is still there and as written;
only a signature checked against a known authority (``ca``) shows who wrote it.
Imports no Zenoh.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass

from swarm.environment.log.digest import SUMMARY, LogDigest
from swarm.orchestrator.analysis.logread import (
    DamagedLogError,
    LogError,
    TornLogWarning,
    iter_messages,
    read_metadata,
)

VERIFIED, ALTERED, INCOMPLETE, UNSEALED = "verified", "altered", "incomplete", "unsealed"
DAMAGED, UNSIGNED = "damaged", "unsigned"  # unreadable bytes; no signature where one was asked
NOT_A_LOG = "not a log"  # not an MCAP file at all (empty, or another kind of file)


@dataclass(frozen=True)
class Verdict:
    status: str  # VERIFIED, ALTERED, INCOMPLETE (torn), UNSEALED (no digest: an old log),
    # DAMAGED (bytes that do not read), UNSIGNED (no signature, and an authority was given),
    # NOT_A_LOG (no MCAP file at all)
    text: str  # one line for people
    messages: int = 0
    signed: bool = False  # the summary carries a signature (it matches its digest if VERIFIED)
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
    """Recompute ``path``'s digest and check its signature: against the authority ``ca`` (a
    run's ``ca.pem``) if given, which then must have signed it.

    A verdict for every file; LogError only for a path that cannot be opened at all.
    """
    seal = Seal()
    try:
        metadata = read_metadata(path)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TornLogWarning)
            for msg in iter_messages(path, decode=False):
                seal.add(msg.topic, msg.log_time_ns, msg.data)
    except DamagedLogError as err:
        return Verdict(DAMAGED, str(err), seal.digest.count)
    except LogError as err:
        if not (os.path.isfile(path) and os.access(path, os.R_OK)):
            raise
        return Verdict(NOT_A_LOG, str(err))  # judged, not a usage error
    torn = any(issubclass(w.category, TornLogWarning) for w in caught)
    return judge(path, seal, metadata, torn, ca)


def claims_signature(metadata: dict) -> bool:
    """Whether the log's ``run`` metadata says its run was secure, so its summary is signed."""
    run = metadata.get("run")
    return isinstance(run, dict) and run.get("signed") == "true"


def judge(path, seal: Seal, metadata: dict, torn: bool, ca=None) -> Verdict:
    """The verdict on a log from what a pass over it gathered (``seal``) and its metadata;
    with ``ca``, only a log signed by that authority's ``env`` is VERIFIED."""
    name = os.fspath(path)
    digest, summaries, after = seal.digest, seal.summaries, seal.after
    if not summaries:
        why = (
            "torn: its run was killed; `swarm log recover` rewrites what is left as a valid file"
            if torn
            else "its run never ended: its environment was killed (its log writer closed "
            "the file whole), or a torn log was recovered"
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
    if not isinstance(covered, list) or sorted(map(str, covered)) != sorted(metadata):
        problems.append(f"metadata records {sorted(metadata)}, the digest covers {covered}")
    for key in sorted(metadata):
        digest.metadata(key, metadata[key])
    if sealed.get("messages") != digest.count:
        problems.append(f"{digest.count} messages, the digest covers {sealed.get('messages')}")
    if sealed.get("sha256") != digest.hexdigest():
        problems.append("the digest does not match its content")
    signature = summary.get("signature")
    signed = isinstance(signature, dict)
    if claims_signature(metadata) and not signed:
        problems.append("its run metadata says it was a secure run, but its /summary is not signed")
    if problems:
        text = f"{name} was altered: " + "; ".join(problems)
        return Verdict(ALTERED, text, digest.count, signed)
    if torn:  # everything the digest covers is there, but the file after it is not
        text = (
            f"{name} is damaged: its content is complete and unaltered, but the file is cut "
            "short after its /summary; `swarm log recover` rewrites it as a valid file"
        )
        return Verdict(DAMAGED, text, digest.count, signed)
    return _signature(name, sealed["sha256"], signature if signed else None, digest.count, ca)


def _signature(name: str, sha256: str, signature: dict | None, count: int, ca) -> Verdict:
    """The verdict on a log whose digest holds: by its signature, if any, and ``ca``."""
    from swarm.environment.errors import PkiError
    from swarm.environment.security import pki

    if signature is None:
        if ca is not None:
            text = f"{name} is not signed: this log claims no secure run, but --pki was given"
            return Verdict(UNSIGNED, text, count)
        return Verdict(VERIFIED, f"{name} is complete and unaltered (not signed)", count)
    try:
        pki.verify(bytes.fromhex(sha256), signature, ca)
    except (PkiError, ValueError) as err:
        return Verdict(ALTERED, f"{name}: {err}", count, True, ca is not None)
    if ca is None:
        note = "signed by the certificate it carries; pass --pki DIR to check whose it is"
        return Verdict(VERIFIED, f"{name} is complete and unaltered, {note}", count, True)
    how = f"and signed by the run's environment ({ca})"
    return Verdict(VERIFIED, f"{name} is complete and unaltered, {how}", count, True, True)

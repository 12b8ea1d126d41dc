"""The access-control policy of a secure run, generated from its run id and robot count.

Zenoh's ``access_control`` section, for the hub (a router) that every client
reaches over mutual TLS; subjects are certificate common names. Everything is
denied unless allowed here:

- robot ``i`` (``robot-i``) may publish only under ``swarm/<run>/robot/i/**``,
  declare only its own liveliness token, subscribe only to ``swarm/<run>/to/i/**``
  and watch the environment's token;
- the ``watcher`` may only subscribe to ``world``, ``fault`` and ``status`` and
  watch the run's liveliness tokens.

"ingress" is what the hub accepts from a client, "egress" what it sends to one.
Zenoh sends a subscriber's declaration to the publishers that match it, and a
client publishes only to subscribers it has heard of: so a robot is also sent
the declaration of the hub's subscriber on ``swarm/<run>/robot/**``. Pure data:
standard library only.
"""

from __future__ import annotations

WATCHED_TOPICS = ("world", "fault", "status")


def robot_name(robot: int) -> str:
    """The common name of robot ``robot``'s certificate."""
    return f"robot-{robot}"


def run_policy(run_id: str, n_robots: int) -> dict:
    """The ``access_control`` config of the hub of run ``run_id`` with robots 0..n_robots-1."""
    run = f"swarm/{run_id}"
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []

    def allow(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> str:
        rules.append(
            {
                "id": rule_id,
                "messages": messages,
                "flows": [flow],
                "permission": "allow",
                "key_exprs": keys,
            }
        )
        return rule_id

    env_token = [f"{run}/alive/env"]
    watch_env = [
        allow(
            "watch-env-in",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            env_token,
        ),
        allow("watch-env-out", ["liveliness_token", "reply"], "egress", env_token),
    ]
    hub_inbox = allow("hub-inbox", ["declare_subscriber"], "egress", [f"{run}/robot/**"])
    for robot in range(n_robots):
        name = robot_name(robot)
        subjects.append({"id": name, "cert_common_names": [name]})
        mine, inbox = [f"{run}/robot/{robot}/**"], [f"{run}/to/{robot}/**"]
        own = [
            allow(f"{name}-publish", ["put"], "ingress", mine),
            allow(f"{name}-subscribe", ["declare_subscriber"], "ingress", inbox),
            allow(f"{name}-receive", ["put"], "egress", inbox),
            allow(f"{name}-token", ["liveliness_token"], "ingress", [f"{run}/alive/{robot}"]),
        ]
        policies.append(
            {"id": f"{name}-policy", "rules": [*own, hub_inbox, *watch_env], "subjects": [name]}
        )
    topics = [f"{run}/{topic}" for topic in WATCHED_TOPICS]
    tokens = [f"{run}/alive/**", f"{run}/version/**"]  # version: for `swarm doctor --pki`
    watcher = [
        allow("watcher-subscribe", ["declare_subscriber"], "ingress", topics),
        allow("watcher-receive", ["put"], "egress", topics),
        allow(
            "watcher-tokens-in",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            tokens,
        ),
        allow("watcher-tokens-out", ["liveliness_token", "reply"], "egress", tokens),
    ]
    subjects.append({"id": "watcher", "cert_common_names": ["watcher"]})
    policies.append({"id": "watcher-policy", "rules": watcher, "subjects": ["watcher"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }

"""The router's access-control list, derived from the protocol's key table (mrta.wire.Keys) and the team.

Deny by default; one zenoh ACL subject per identity, matched by the common
name of its TLS certificate (so only mutual-TLS links get any permission). What
each role may do, by key (docs/protocol.md sec. 1; R = mrta/<team>):

| role      | puts (and its tokens)                                    | reads                               |
|-----------|----------------------------------------------------------|-------------------------------------|
| robot rK  | R/robot/rK/state, R/near/*/*/rK, R/robot/rK/info, R/heartbeat/rK, token R/alive/agent/rK/* | R/robot/rK/cmd, states, R/near/**; allocator tokens |
| allocator | R/robot/*/cmd, allocation, specialization[, tick], R/task/reply/*, R/tasks, R/heartbeat/NAME, token R/alive/allocator/NAME/* | states, robot info, psi, heartbeats, R/task/op/*; agent and learner tokens |
| operator  | R/task/op/NAME (task operations, docs/missions.md)       | R/task/reply/NAME, R/tasks          |
| learner   | R/psi/*, R/heartbeat/NAME, token R/alive/learner/NAME/*    | states                              |
| viewer    | nothing                                                  | R/** and every token                |

A put needs two grants: *ingress* on the sender's link and *egress* on each
receiver's. A publisher must also be told (egress declare_subscriber) that its
keys are subscribed, or zenoh's write-side filtering keeps its puts home; the
ACL passes a declaration only if its key expression lies inside the rule's, and
subscribers use wildcards (robot/*/state, **), so a publisher is told of every
subscription in the team: key expressions, never data.

A robot puts a copy of its state on its output point's cell key in real time (R/near/<i>/<j>/rK,
agents/guard.py): on any cell, since it moves, but only under its own id; the receivers check the rest
(the bounds, the payload's robot against the key's, the point against the cell).
"""

from __future__ import annotations

from dataclasses import dataclass

from mrta.wire import Keys

ROLES = ("robot", "allocator", "learner", "viewer", "operator")


@dataclass(frozen=True)
class Grants:
    """The keys one identity may touch, by kind."""

    put: tuple[str, ...] = ()  # it publishes (ingress put/delete)
    token: tuple[str, ...] = ()  # it declares liveliness tokens on
    read: tuple[str, ...] = ()  # it subscribes to (ingress declare_subscriber, egress put/delete)
    watch: tuple[str, ...] = ()  # it watches liveliness on (subscriber and query in, tokens and replies out)


def grants(keys: Keys, role: str, name: str) -> Grants:
    """What identity `name` in `role` may do (the table above)."""
    if role == "robot":
        return Grants(
            put=(keys.state(name), keys.near_own(name), keys.info(name), keys.heartbeat(name)),
            token=(keys.alive_any("agent", name),),
            # states: its own safety filter's neighbours (lock-step: all; real time: near it)
            read=(keys.cmd(name), keys.all_states, keys.all_near),
            watch=(keys.all_alive("allocator"),),
        )
    if role == "allocator":
        return Grants(
            put=(
                keys.all_cmds,
                keys.allocation,
                keys.specialization,
                keys.all_task_replies,
                keys.tasks,
                keys.heartbeat(name),
            ),
            token=(keys.alive_any("allocator", name),),
            read=(keys.all_states, keys.all_info, keys.all_psi, keys.all_heartbeats, keys.all_task_ops),
            watch=(keys.all_alive("agent"), keys.all_alive("learner")),
        )
    if role == "learner":
        return Grants(
            put=(keys.all_psi, keys.heartbeat(name)),
            token=(keys.alive_any("learner", name),),
            read=(keys.all_states,),
            watch=(keys.all_alive("allocator"),),
        )
    if role == "operator":
        return Grants(put=(keys.task_op(name),), read=(keys.task_reply(name), keys.tasks))
    if role == "viewer":
        return Grants(read=(keys.everything,), watch=(keys.all_alive(),))
    raise ValueError(f"role {role!r} not in {ROLES}")


def _rule(rid: str, messages: list, flow: str, key_exprs) -> dict:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": list(key_exprs)}


def identity_rules(name: str, g: Grants, team_keys: str) -> list[dict]:
    """The zenoh ACL rules for one identity (ids prefixed by its name); `team_keys` is mrta/<team>/**."""
    rules = []
    if g.put:
        rules += [
            _rule(f"{name}-put", ["put", "delete"], "ingress", g.put),
            _rule(f"{name}-matching", ["declare_subscriber"], "egress", [team_keys]),
        ]
    if g.token:
        rules.append(_rule(f"{name}-token", ["liveliness_token"], "ingress", g.token))
    if g.read:
        rules += [
            _rule(f"{name}-subscribe", ["declare_subscriber"], "ingress", g.read),
            _rule(f"{name}-receive", ["put", "delete"], "egress", g.read),
        ]
    if g.watch:
        rules += [
            _rule(f"{name}-watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", g.watch),
            _rule(f"{name}-tokens", ["liveliness_token", "reply"], "egress", g.watch),
        ]
    return rules


def access_control(keys: Keys, identities: dict[str, str]) -> dict:
    """zenoh's `access_control` section: deny by default, one subject (certificate CN) per identity.

    `identities` maps name -> role for every identity that may act (the revoked are left out).
    """
    rules, subjects, policies = [], [], []
    for name, role in sorted(identities.items()):
        mine = identity_rules(name, grants(keys, role, name), keys.everything)
        if not mine:
            continue
        rules += mine
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": [r["id"] for r in mine], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}

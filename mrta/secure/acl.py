"""The router's access-control list, derived from the protocol's key table (mrta.wire.Keys) and the team.

Deny by default; one zenoh ACL subject per identity, matched by the common name of its TLS certificate, so
only mutual-TLS links get any permission. What each role may put and read: docs/deploy.md sec. 3. A put
needs ingress on the sender's link and egress on each receiver's; a publisher must also be told (egress
declare_subscriber) that its keys are subscribed, or zenoh's write-side filtering keeps its puts home, so
each identity may see every subscription's key expression (never its data). A robot may put its state on
any cell key (R/near/<i>/<j>/rK) but only under its own id; the receivers check the rest.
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

"""The start handshake, instead of a sleep before the start.

Every DMR node reports on /dmr/ready (transient-local, so a late listener gets each node's last
report) how many publishers each of its subscriptions has matched and how many subscriptions each
of its publishers has, again whenever a count changes. Whoever starts a run (the launcher, `launch
replay`) reads the reports and starts once every party sees every other: each subscription has
matched as many publishers as the parties publish on its topic, each publisher as many
subscriptions as they subscribe. Both sides, because DDS matches them one at a time: a reader that
has not yet matched a writer drops what the writer sends it (period 0, under load).

Topics only outsiders publish (a mocap driver on hardware) ask for nothing here; the launcher
checks those by their messages.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from .topics import READY

IGNORED = {"/rosout", "/parameter_events", READY.name}  # rclpy's own and the handshake itself
IN, OUT = "in", "out"  # a subscription's publisher count, a publisher's subscription count


def counts(publishers=(), subscriptions=()) -> dict[tuple[str, str], int]:
    """(IN|OUT, topic) -> matched count of these rclpy publishers and subscriptions. Two
    subscriptions of one node on one topic (the time source's /clock and the node's own) are one
    party: the smaller count."""
    out: dict[tuple[str, str], int] = {}
    for direction, entities, count in ((IN, subscriptions, "get_publisher_count"), (OUT, publishers, "get_subscription_count")):
        for entity in entities:
            if entity.topic_name not in IGNORED:
                key = (direction, entity.topic_name)
                n = getattr(entity, count)()
                out[key] = min(out.get(key, n), n)
    return out


def report(name: str, matched: dict[tuple[str, str], int]) -> DiagnosticStatus:
    values = [KeyValue(key=f"{d} {t}", value=str(n)) for (d, t), n in sorted(matched.items())]
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message="matched counts", values=values)


def parse(msg: DiagnosticStatus) -> dict[tuple[str, str], int]:
    out = {}
    for kv in msg.values:
        direction, _, topic = kv.key.partition(" ")
        out[(direction, topic)] = int(kv.value)
    return out


class Handshake:
    """The starter's side: collects the reports and says what is not matched yet. The starter
    (its `node`) is a party too, with every publisher and subscription it has when asked (the
    launcher publishes /dmr/start and, in --fast, reads /dmr/finished; replay publishes the bag's
    topics): one left out would let its match stand in for a party's in a writer's count (the
    launcher's reader of the bridge's voltage for the estimator's, which then missed period 0's)."""

    def __init__(self, node):
        self.reports: dict[str, dict[tuple[str, str], int]] = {}
        self.node = node
        self._peers: dict[tuple[str, str, str], list[int]] = {}  # (party, IN|OUT, topic) -> [at the kill, lowest since]
        self._sub = node.create_subscription(DiagnosticStatus, READY.name, self._on, READY.qos(100))

    def _on(self, msg):
        try:
            self.reports[msg.name] = parse(msg)
        except ValueError:
            return  # not one of ours
        self._note_lowest(msg.name, self.reports[msg.name])

    def _note_lowest(self, party, matched):
        for (p, d, t), seen in self._peers.items():
            if p == party and (d, t) in matched:
                seen[1] = min(seen[1], matched[(d, t)])

    def _parties(self):
        return {**self.reports, "(starter)": counts(self.node.publishers, self.node.subscriptions)}

    def forget(self, names):
        """At a kill or death of `names`: their reports go (a respawn reports anew), and each
        peer's count on their topics is kept as it is now, the dead in it, for rejoined(),
        besides what earlier dead not yet back keep (but not what the newly dead kept)."""
        old = {key for n in names for key in self.reports.pop(n, {})}
        self._peers = {key: seen for key, seen in self._peers.items() if key[0] not in names}
        self._peers.update(
            {
                (party, d, t): [n, n]
                for party, matched in self._parties().items()
                if party not in names
                for (d, t), n in matched.items()
                if (IN if d == OUT else OUT, t) in old
            }
        )

    def rejoined(self, names) -> list[str]:
        """What keeps the respawned `names` from being matched both ways again (nothing: back),
        one line per gap. Their own new reports by the gap rule; and each peer's count on their
        topics must hold the new node besides the dead one, whose endpoints stay matched at the
        peers until Fast DDS's lease runs out (20 s by default): one more than at the kill or,
        if it fell below that meanwhile (the lease ran out), back to it."""
        parties = self._parties()
        self._note_lowest("(starter)", parties["(starter)"])
        out = [f"{n}: no report yet" for n in names if n not in self.reports]
        out += [g for g in gaps(parties) if g.partition(":")[0] in names]
        for (party, d, t), (at_kill, lowest) in self._peers.items():
            expired = lowest < at_kill
            need = at_kill if expired else at_kill + 1
            n = parties.get(party, {}).get((d, t), 0)
            if n < need:
                dead = "the dead one's lease ran out" if expired else "the dead one's still counted"
                out.append(f"{party}: {n} of {need} {'publishers' if d == IN else 'subscribers'} on {t} ({dead})")
        if not out:
            self._peers = {}  # all back: the next kill keeps its own counts
        return out

    def unmatched(self, names) -> list[str]:
        """What stops the start of a run of the nodes `names` (nothing: go), one line per gap."""
        missing = [f"{n}: no report yet" for n in names if n not in self.reports]
        parties = {n: self.reports[n] for n in names if n in self.reports}
        parties["(starter)"] = counts(self.node.publishers, self.node.subscriptions)
        return missing + gaps(parties)


def gaps(parties: dict[str, dict[tuple[str, str], int]]) -> list[str]:
    """The handshake's rule on the parties' matched counts: a subscription must have matched as
    many publishers as there are parties publishing its topic, a publisher as many subscriptions
    as there are parties subscribing it."""
    has = {IN: {}, OUT: {}}
    for matched in parties.values():
        for d, t in matched:
            has[d][t] = has[d].get(t, 0) + 1
    out = []
    for party, matched in parties.items():
        for (d, t), n in sorted(matched.items()):
            need = has[OUT if d == IN else IN].get(t, 0)
            if n < need:
                out.append(f"{party}: {n} of {need} {'publishers' if d == IN else 'subscribers'} on {t}")
    return out

"""The lab's network: one Linux network namespace per service, each joined to the
router's namespace by its own veth pair, shaped with ``tc`` and made lossy with nftables.

Nothing here touches the host's own interfaces, routes, qdiscs or firewall: every veth
is created directly inside two of the lab's namespaces (``ip link add ... netns A type
veth peer ... netns B``), every address, qdisc and nftables table lives on those veths,
and deleting the namespaces deletes all of it. Every namespace is named
``hddpgnl-<lab>-<role>``, so ``remove_leftovers`` finds what a killed lab left behind.

Per link (router side ``to-<role>``, the other side ``uplink``):

- **bandwidth**: a ``tbf`` qdisc on the egress of *both* ends (so download and upload
  are each capped at the rate), its queue bounded by ``queue_ms`` at the rate;
- **loss**: an nftables ``netdev`` ingress chain on both ends with
  ``numgen random mod 10000 < N drop`` — each packet arriving on the link is dropped
  independently with probability N/10000 (the kernel has no ``netem``). GSO is limited to
  one segment per packet (``gso_max_segs 1``) so a drop is one MTU-sized packet, as on a
  wire, not a 64 KB super-packet;
- **partition**: ``down`` (carrier lost: both ends see the interface go down) or
  ``blackhole`` (an nftables rule drops everything silently, as a broken path does).

Delay is not emulated by the kernel here (no ``netem``, no ``fq`` for EDT pacing).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from dataclasses import dataclass

from hddpg.errors import ConfigError

PREFIX = "hddpgnl-"
"""Every namespace of every lab starts with this (``remove_leftovers`` looks for it)."""
ROUTER_PORT = 7447
"""The router listens here in its own namespace: no other process shares its ports."""
NFT_TABLE = "hddpgnl"
MTU = 1500


class LabError(RuntimeError):
    """A command that builds or changes the lab failed (the line says which)."""


def sh(*args: str, check: bool = True) -> str:
    """Run one command (no shell) and return its stdout; a failure raises ``LabError``."""
    try:
        done = subprocess.run(args, check=False, capture_output=True, text=True, timeout=30)
    except FileNotFoundError as e:
        raise LabError(f"{args[0]}: not installed ({e.strerror})") from None
    except subprocess.TimeoutExpired:
        raise LabError(f"{' '.join(args)}: no answer in 30 s") from None
    if check and done.returncode != 0:
        why = (done.stderr or done.stdout).strip().splitlines()
        raise LabError(f"{' '.join(args)}: {why[-1] if why else f'exit {done.returncode}'}")
    return done.stdout


def netns(ns: str, *args: str, check: bool = True) -> str:
    return sh("ip", "netns", "exec", ns, *args, check=check)


def parse_rate(text: str) -> int:
    """``10mbit`` / ``100Mbit`` / ``1gbit`` / ``500kbit`` → bits per second."""
    t = text.strip().lower().removesuffix("/s").removesuffix("ps")
    units = {"gbit": 10**9, "mbit": 10**6, "kbit": 10**3}
    unit = next((u for u in units if t.endswith(u)), None)
    if unit is None:
        raise ConfigError(f"rate {text!r}: expected a number with kbit, mbit or gbit (10mbit)")
    number, scale = t[: -len(unit)], units[unit]
    try:
        bits = float(number) * scale
    except ValueError:
        raise ConfigError(f"rate {text!r}: {number!r} is not a number") from None
    if not 8_000 <= bits <= 100 * 10**9:
        raise ConfigError(f"rate {text!r}: expected 8kbit to 100gbit")
    return int(bits)


@dataclass(frozen=True)
class Shape:
    """What one link does to the packets on it."""

    rate_bps: int | None = None
    """Cap in each direction (None: the veth's own speed)."""
    loss_pct: float = 0.0
    """Independent drop probability of each packet, per direction (percent)."""
    queue_ms: float = 50.0
    """How much the shaper's queue holds, in milliseconds at the rate (then tail drop)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_pct <= 100.0:
            raise ConfigError(f"loss {self.loss_pct} %: expected 0 to 100")
        if not 1.0 <= self.queue_ms <= 10_000.0:
            raise ConfigError(f"queue {self.queue_ms} ms: expected 1 to 10000")

    def describe(self) -> str:
        rate = "unshaped" if self.rate_bps is None else f"{self.rate_bps / 1e6:g} Mbit/s"
        return rate + (f", {self.loss_pct:g} % loss" if self.loss_pct else "")


@dataclass(frozen=True)
class Link:
    """The veth pair between the router's namespace and one other."""

    role: str
    index: int
    router_ns: str
    ns: str

    @property
    def router_dev(self) -> str:
        return f"to-{self.role}"[:15]

    @property
    def dev(self) -> str:
        return "uplink"

    @property
    def router_ip(self) -> str:
        return f"10.213.{self.index}.1"

    @property
    def ip(self) -> str:
        return f"10.213.{self.index}.2"

    def ends(self) -> tuple[tuple[str, str], tuple[str, str]]:
        """(namespace, device) of the router's end, then of the service's end."""
        return (self.router_ns, self.router_dev), (self.ns, self.dev)


class Network:
    """A lab's namespaces and links; ``close`` (or leaving the ``with``) deletes them."""

    def __init__(self, lab: str, roles: list[str]) -> None:
        if len(roles) > 250:
            raise ConfigError(f"{len(roles)} services: the lab addresses at most 250")
        self.lab = lab
        self.router_ns = self.ns_of("router")
        self.links = {
            role: Link(role, i + 1, self.router_ns, self.ns_of(role))
            for i, role in enumerate(roles)
        }
        self.created: list[str] = []

    def ns_of(self, role: str) -> str:
        return f"{PREFIX}{self.lab}-{role}"

    def __enter__(self) -> Network:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- building ----------------------------------------------------------------------
    def build(self) -> None:
        """Make the namespaces and links; on any failure delete what was made and raise."""
        try:
            for ns in [self.router_ns, *(link.ns for link in self.links.values())]:
                sh("ip", "netns", "add", ns)
                self.created.append(ns)
                sh("ip", "-n", ns, "link", "set", "lo", "up")
            for link in self.links.values():
                self._connect(link)
        except BaseException:
            self.close()
            raise

    def _connect(self, link: Link) -> None:
        (rns, rdev), (ns, dev) = link.ends()
        sh(
            "ip",
            "link",
            "add",
            rdev,
            "netns",
            rns,
            "type",
            "veth",
            "peer",
            "name",
            dev,
            "netns",
            ns,
        )
        for n, d, ip in ((rns, rdev, link.router_ip), (ns, dev, link.ip)):
            sh("ip", "-n", n, "link", "set", "dev", d, "gso_max_segs", "1")
            sh("ip", "-n", n, "addr", "add", f"{ip}/30", "dev", d)
            sh("ip", "-n", n, "link", "set", "dev", d, "up")
            # an nftables table per end: a loss rule and a partition rule, both inert
            t = _table(d)
            _nft(n, f"add table netdev {t}")
            _nft(
                n,
                f"add chain netdev {t} ingress "
                f"{{ type filter hook ingress device {d} priority 0 ; policy accept ; }}",
            )
            _nft(n, f"add chain netdev {t} loss")
            _nft(n, f"add chain netdev {t} cut")
            _nft(n, f"add rule netdev {t} ingress jump cut")
            _nft(n, f"add rule netdev {t} ingress jump loss")

    def shape(self, role: str, shape: Shape) -> None:
        """Apply ``shape`` to the link of ``role`` (replacing what it had)."""
        for ns, dev in self.links[role].ends():
            sh("ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", dev, "root", check=False)
            if shape.rate_bps is not None:
                rate_bytes = shape.rate_bps / 8
                burst = max(4 * MTU, int(rate_bytes * 0.004))  # 4 ms of the rate, ≥ 4 packets
                limit = max(burst + MTU, int(rate_bytes * shape.queue_ms / 1000))
                netns(
                    ns,
                    "tc",
                    "qdisc",
                    "add",
                    "dev",
                    dev,
                    "root",
                    "tbf",
                    "rate",
                    str(shape.rate_bps),
                    "burst",
                    str(burst),
                    "limit",
                    str(limit),
                )
            _nft(ns, f"flush chain netdev {_table(dev)} loss")
            if shape.loss_pct > 0:
                n = round(shape.loss_pct * 100)
                _nft(
                    ns,
                    f"add rule netdev {_table(dev)} loss numgen random mod 10000 < {n} "
                    "counter drop",
                )

    # -- faults ------------------------------------------------------------------------
    def cut(self, role: str, mode: str = "down") -> None:
        """Partition ``role``'s link: ``down`` (carrier lost) or ``blackhole`` (silent)."""
        link = self.links[role]
        if mode == "down":
            sh("ip", "-n", link.ns, "link", "set", "dev", link.dev, "down")
        elif mode == "blackhole":
            for ns, dev in link.ends():
                _nft(ns, f"flush chain netdev {_table(dev)} cut")
                _nft(ns, f"add rule netdev {_table(dev)} cut counter drop")
        else:
            raise ConfigError(f"partition mode {mode!r}: expected down or blackhole")

    def cut_router_end(self, role: str) -> None:
        """Take the router's end of ``role``'s link down (the router's machine leaves)."""
        link = self.links[role]
        sh("ip", "-n", link.router_ns, "link", "set", "dev", link.router_dev, "down")

    def heal(self, role: str) -> None:
        """Undo ``cut`` or ``cut_router_end`` (any mode)."""
        for ns, dev in self.links[role].ends():
            _nft(ns, f"flush chain netdev {_table(dev)} cut")
            sh("ip", "-n", ns, "link", "set", "dev", dev, "up")

    # -- reading -----------------------------------------------------------------------
    def counters(self, role: str) -> dict[str, int]:
        """Bytes and packets on ``role``'s link: ``down_*`` towards the service (the
        router's end sends them), ``up_*`` from it, and packets the loss rules dropped."""
        link = self.links[role]
        (rns, rdev), (ns, dev) = link.ends()
        down = _link_stats(rns, rdev)
        up = _link_stats(ns, dev)
        return {
            "down_bytes": down["tx"]["bytes"],
            "down_packets": down["tx"]["packets"],
            "up_bytes": up["tx"]["bytes"],
            "up_packets": up["tx"]["packets"],
            "down_lost": _dropped(ns, dev, "loss"),
            "up_lost": _dropped(rns, rdev, "loss"),
            "down_shaper_drops": _tbf_drops(rns, rdev),
            "up_shaper_drops": _tbf_drops(ns, dev),
        }

    # -- teardown ----------------------------------------------------------------------
    def close(self) -> None:
        """Stop every process still in the lab's namespaces, then delete them."""
        for ns in reversed(self.created):
            delete_namespace(ns)
        self.created.clear()


def _nft(ns: str, command: str) -> None:
    netns(ns, "nft", command)


def _link_stats(ns: str, dev: str) -> dict[str, dict[str, int]]:
    data = json.loads(sh("ip", "-n", ns, "-s", "-j", "link", "show", "dev", dev))
    stats = data[0]["stats64"]
    return {"tx": stats["tx"], "rx": stats["rx"]}


def _table(dev: str) -> str:
    """One nftables table per link end: a namespace (the router's) has many links."""
    return f"{NFT_TABLE}_{dev.replace('-', '_')}"


def _dropped(ns: str, dev: str, chain: str) -> int:
    out = netns(ns, "nft", "-j", "list", "chain", "netdev", _table(dev), chain)
    total = 0
    for item in json.loads(out).get("nftables", []):
        for expr in item.get("rule", {}).get("expr", []):
            if "counter" in expr:
                total += int(expr["counter"]["packets"])
    return total


def _tbf_drops(ns: str, dev: str) -> int:
    data = json.loads(netns(ns, "tc", "-s", "-j", "qdisc", "show", "dev", dev))
    return sum(int(q.get("drops", 0)) for q in data if q.get("kind") == "tbf")


def namespace_pids(ns: str) -> list[int]:
    out = sh("ip", "netns", "pids", ns, check=False)
    return [int(p) for p in out.split() if p.isdigit()]


def delete_namespace(ns: str) -> None:
    """SIGKILL every process left in ``ns`` (the lab started them all), then delete it."""
    for _ in range(50):
        pids = namespace_pids(ns)
        if not pids:
            break
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.1)
    sh("ip", "netns", "del", ns, check=False)


def lab_namespaces(lab: str | None = None) -> list[str]:
    """The namespaces of one lab (or of every lab) that exist now."""
    out = sh("ip", "netns", "list", check=False)
    names = [line.split()[0] for line in out.splitlines() if line.strip()]
    want = PREFIX if lab is None else f"{PREFIX}{lab}-"
    return [n for n in names if n.startswith(want)]


def remove_leftovers(lab: str | None = None) -> list[str]:
    """Delete what a killed lab left (its namespaces, with their veths, rules and
    processes); returns the names removed."""
    found = lab_namespaces(lab)
    for ns in found:
        delete_namespace(ns)
    return found


def check_can_build() -> None:
    """Raise ``LabError`` with one line when this machine cannot make the lab."""
    if os.geteuid() != 0:
        raise LabError("the network lab needs root (it makes network namespaces)")
    for tool in ("ip", "tc", "nft"):
        sh(tool, "-V") if tool != "nft" else sh("nft", "--version")

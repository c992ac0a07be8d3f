"""The example Zenoh configs for TLS, user/password and access control load and work.

Each example is used as shipped, except that its placeholder paths (``/etc/hddpg/zenoh/``)
point to files made here at test time — certificates from ``openssl``, a password
dictionary — and endpoints are overridden to free loopback ports, exactly as a
deployment overrides them with ``--zenoh-listen`` / ``--zenoh-connect``.
"""

import json
import queue
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from protocol.errors import SessionError
from protocol.session import SessionConfig, build_zenoh_config, free_tcp_port, open_session
from protocol.streams import has_subscribers

CONFIGS = Path(__file__).resolve().parents[2] / "protocol" / "configs"
PLACEHOLDER = "/etc/hddpg/zenoh/"


def localized(name, directory):
    """A copy of an example config whose placeholder paths point into ``directory``."""
    text = (CONFIGS / name).read_text().replace(PLACEHOLDER, f"{directory}/")
    path = Path(directory) / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.json5")))
def test_every_example_config_loads_and_keeps_multicast_off(name):
    conf = zenoh.Config.from_file(str(CONFIGS / name))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    built = build_zenoh_config(SessionConfig(config_file=str(CONFIGS / name)))
    assert json.loads(built.get_json("mode")) in ("router", "client")


def test_there_is_an_example_for_tls_user_password_and_access_control():
    names = {p.name for p in CONFIGS.glob("*.json5")}
    assert {"router_tls.json5", "client_tls.json5", "router_usrpwd.json5", "client_usrpwd.json5",
            "router_acl.json5"} <= names  # fmt: skip


def start_router(example, directory, opened, where="tcp/127.0.0.1"):
    """Open the example router config (localized to ``directory``) on a free port."""
    endpoint = f"{where}:{free_tcp_port()}"
    cfg = SessionConfig(config_file=localized(example, directory), listen=(endpoint,))
    opened.append(open_session(cfg))
    return endpoint


def client(config_file, endpoint, user=None, password=None):
    conf = build_zenoh_config(
        SessionConfig(mode="client", connect=(endpoint,), config_file=config_file)
    )
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise SessionError(str(e)) from None


def exchange(sender, receiver, key, wait_until):
    """True when a put from ``sender`` on ``key`` reaches ``receiver``."""
    inbox = queue.Queue()
    receiver.declare_subscriber(key, inbox.put)
    pub = sender.declare_publisher(key)
    wait_until(lambda: has_subscribers(pub), what=f"a subscriber on {key}")
    pub.put(b"hello")
    return inbox.get(timeout=10).payload.to_bytes() == b"hello"


class Opened(list):
    def add(self, session):
        self.append(session)
        return session


@pytest.fixture
def opened():
    """Sessions opened by a test, closed at teardown even when the test fails."""
    sessions = Opened()
    yield sessions
    for s in reversed(sessions):
        s.close()


@pytest.fixture
def credentials(tmp_path):
    (tmp_path / "credentials.txt").write_text(
        "sim:sim-secret\nlearner:learner-secret\nviewer:viewer-secret\n"
    )
    return tmp_path


def test_user_password_router_admits_known_users_only(credentials, wait_until, opened):
    endpoint = start_router("router_usrpwd.json5", credentials, opened)
    client_file = str(CONFIGS / "client_usrpwd.json5")
    sim = opened.add(client(client_file, endpoint, "sim", "sim-secret"))
    learner = opened.add(client(client_file, endpoint, "learner", "learner-secret"))
    assert exchange(sim, learner, "hddpg/v1/sec/experience/sim-0", wait_until)
    with pytest.raises(SessionError):
        client(client_file, endpoint, "sim", "wrong")
    with pytest.raises(SessionError):
        client(client_file, endpoint, "mallory", "sim-secret")
    with pytest.raises(SessionError):
        open_session(SessionConfig(mode="client", connect=(endpoint,)))  # no credentials


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_ca_and_router_cert(directory, ca_name="ca"):
    """A throw-away CA and a router certificate for localhost (EC P-256), made with openssl."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    openssl("req", "-x509", *ec, "-keyout", f"{ca_name}.key.pem", "-out", f"{ca_name}.pem",
            "-days", "2", "-subj", "/CN=hddpg test CA", cwd=directory)  # fmt: skip
    openssl("req", *ec, "-keyout", "router.key.pem", "-out", "router.csr", "-subj", "/CN=localhost",
            cwd=directory)  # fmt: skip
    (Path(directory) / "ext.cnf").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    ca = ["-CA", f"{ca_name}.pem", "-CAkey", f"{ca_name}.key.pem", "-CAcreateserial"]
    openssl("x509", "-req", "-in", "router.csr", *ca, "-out", "router.pem", "-days", "2",
            "-extfile", "ext.cnf", cwd=directory)  # fmt: skip


def test_tls_router_and_client_configs_talk_and_an_unknown_ca_is_refused(
    tmp_path, wait_until, opened
):
    make_ca_and_router_cert(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    make_ca_and_router_cert(other)
    endpoint = start_router("router_tls.json5", tmp_path, opened, "tls/localhost")
    client_file = localized("client_tls.json5", tmp_path)
    a, b = opened.add(client(client_file, endpoint)), opened.add(client(client_file, endpoint))
    assert exchange(a, b, "hddpg/v1/sec/weights", wait_until)
    untrusting = localized("client_tls.json5", other)  # trusts another CA
    with pytest.raises(SessionError):
        client(untrusting, endpoint)
    with pytest.raises(SessionError):  # plain TCP to a TLS port
        open_session(SessionConfig(mode="client", connect=(endpoint.replace("tls/", "tcp/"),)))


def acl_router(directory, opened, edits=()):
    """The shipped access-control router on a free port, with ``edits`` (old, new) applied."""
    text = Path(localized("router_acl.json5", directory)).read_text()
    for old, new in edits:
        assert old in text or new in text, f"the ACL example no longer contains {old!r}"
        text = text.replace(old, new)
    path = Path(directory) / "router_acl_edited.json5"
    path.write_text(text)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    opened.append(open_session(SessionConfig(config_file=str(path), listen=(endpoint,))))
    return endpoint


def received_until(inbox, wanted, timeout_s=20.0):
    """Every (key, payload) from ``inbox`` until all of ``wanted`` have arrived (or time out)."""
    seen, deadline = [], time.monotonic() + timeout_s
    while not set(wanted) <= set(seen):
        left = deadline - time.monotonic()
        if left <= 0:
            pytest.fail(f"timed out waiting for {sorted(set(wanted) - set(seen))}; got {seen}")
        try:
            sample = inbox.get(timeout=left)
        except queue.Empty:
            continue
        seen.append((str(sample.key_expr), sample.payload.to_bytes()))
    return seen


def router_round_trip(session, key="hddpg/v1/acl/alive/**"):
    """Returns once the router has answered ``session``: what it sent before was processed."""
    list(session.liveliness().get(key, timeout=10))


def test_access_control_lets_each_role_do_only_its_part(credentials, wait_until, opened):
    endpoint = start_router("router_acl.json5", credentials, opened)
    client_file = str(CONFIGS / "client_usrpwd.json5")
    learner = opened.add(client(client_file, endpoint, "learner", "learner-secret"))
    sim = opened.add(client(client_file, endpoint, "sim", "sim-secret"))
    viewer = opened.add(client(client_file, endpoint, "viewer", "viewer-secret"))
    got, viewer_got = queue.Queue(), queue.Queue()
    learner.declare_subscriber("hddpg/v1/acl/experience/*", got.put)
    viewer.declare_subscriber("hddpg/v1/acl/metrics/**", viewer_got.put)
    sim_pub = sim.declare_publisher("hddpg/v1/acl/experience/sim-0")
    viewer_pub = viewer.declare_publisher("hddpg/v1/acl/experience/sim-0")
    wait_until(lambda: has_subscribers(sim_pub), what="the learner's subscription at the sim")
    # the router hides the learner from a viewer (a viewer's put is then never even sent:
    # that its put is denied is tested with a viewer told of the listener, below)
    assert not has_subscribers(viewer_pub)
    sim_pub.put(b"from-sim")
    experience = "hddpg/v1/acl/experience/sim-0"
    assert received_until(got, [(experience, b"from-sim")]) == [(experience, b"from-sim")]
    sim_metrics = sim.declare_publisher("hddpg/v1/acl/metrics/sim/sim-0")
    wait_until(lambda: has_subscribers(sim_metrics), what="the viewer's subscription at the sim")
    sim_metrics.put(b"sim-metrics")
    assert viewer_got.get(timeout=10).payload.to_bytes() == b"sim-metrics"
    sim_got = queue.Queue()
    sim.declare_subscriber("hddpg/v1/acl/weights", sim_got.put)
    learner_weights = learner.declare_publisher("hddpg/v1/acl/weights")
    wait_until(lambda: has_subscribers(learner_weights), what="the sim's weights subscription")
    learner_weights.put(b"weights-v1")  # a sim receives the learner's weights
    assert sim_got.get(timeout=10).payload.to_bytes() == b"weights-v1"
    learner.declare_queryable(
        "hddpg/v1/acl/weights/latest", lambda q: q.reply("hddpg/v1/acl/weights/latest", b"latest")
    )
    replies = []
    wait_until(
        lambda: (
            replies.extend(
                r.ok.payload.to_bytes()
                for r in sim.get("hddpg/v1/acl/weights/latest", timeout=1)
                if r.ok
            )
            or replies
        ),
        what="a reply from weights/latest",
    )
    assert replies[0] == b"latest"


# An attacker who knows a learner listens on weights: the router tells sims of weights
# subscribers (as the open router does), so a sim's weights publisher matches and sends.
TELL_SIMS_OF_WEIGHTS_LISTENERS = (
    '"hddpg/v1/*/experience/*", "hddpg/v1/*/metrics/**",\n',
    '"hddpg/v1/*/experience/*", "hddpg/v1/*/metrics/**", "hddpg/v1/*/weights",\n',
)
# The mistake these tests must catch: the sims' publish rule also covering weights.
LET_SIMS_PUT_WEIGHTS = (
    'key_exprs: ["hddpg/v1/*/experience/*", "hddpg/v1/*/metrics/sim/*"',
    'key_exprs: ["hddpg/v1/*/weights", "hddpg/v1/*/experience/*", "hddpg/v1/*/metrics/sim/*"',
)


def forged_weights_attempt(directory, opened, wait_until, edits):
    """A simulator identity puts forged weights while a learner-rights session listens.

    Returns what the listener received by the time two later messages that must arrive
    have arrived: the sim's own experience put (the sim is connected and allowed its own
    part) and the learner's real weights on the same key, put only after the router has
    answered the sim, so a forgery the router let through is ahead of it on the way.
    """
    endpoint = acl_router(directory, opened, edits)
    client_file = str(CONFIGS / "client_usrpwd.json5")
    listener = opened.add(client(client_file, endpoint, "learner", "learner-secret"))
    learner = opened.add(client(client_file, endpoint, "learner", "learner-secret"))
    sim = opened.add(client(client_file, endpoint, "sim", "sim-secret"))
    weights, experience = "hddpg/v1/acl/weights", "hddpg/v1/acl/experience/sim-0"
    got = queue.Queue()
    listener.declare_subscriber(weights, got.put)
    listener.declare_subscriber("hddpg/v1/acl/experience/*", got.put)
    sim_experience = sim.declare_publisher(experience)
    sim_weights = sim.declare_publisher(weights)
    learner_weights = learner.declare_publisher(weights)
    wait_until(lambda: has_subscribers(sim_experience), what="the listener seen at the sim")
    wait_until(lambda: has_subscribers(learner_weights), what="the listener seen at the learner")
    if TELL_SIMS_OF_WEIGHTS_LISTENERS in edits:
        wait_until(lambda: has_subscribers(sim_weights), what="the weights listener at the sim")
    sim_weights.put(b"forged-by-publisher")
    sim.put(weights, b"forged-by-session-put")
    sim_experience.put(b"sim-experience-after-forgery")
    router_round_trip(sim)  # the router has handled the forged puts: a forwarded one is
    learner_weights.put(b"learner-weights")  # queued to the listener before this, same key
    return received_until(
        got, [(experience, b"sim-experience-after-forgery"), (weights, b"learner-weights")]
    )


FORGED = {b"forged-by-publisher", b"forged-by-session-put"}


@pytest.mark.parametrize(
    "edits",
    [(), (TELL_SIMS_OF_WEIGHTS_LISTENERS,)],
    ids=["shipped-config", "sim-knows-the-listener"],
)
def test_a_simulator_cannot_publish_weights_under_access_control(
    credentials, wait_until, opened, edits
):
    seen = forged_weights_attempt(credentials, opened, wait_until, edits)
    assert ("hddpg/v1/acl/weights", b"learner-weights") in seen  # the learner's put is delivered
    assert not FORGED & {payload for _, payload in seen}, seen  # the simulator's is not


@pytest.mark.parametrize(
    "edits",
    [(LET_SIMS_PUT_WEIGHTS, TELL_SIMS_OF_WEIGHTS_LISTENERS)],
    ids=["sims-allowed-to-put-weights"],
)
def test_the_forged_weights_check_sees_a_forgery_when_the_rules_let_it_through(
    credentials, wait_until, opened, edits
):
    """The check above can fail: with the sims' publish rule widened, the forgery arrives."""
    seen = forged_weights_attempt(credentials, opened, wait_until, edits)
    assert {payload for _, payload in seen} >= FORGED, seen


# An attacker who knows a learner listens on experience: the router tells viewers of
# experience subscribers, so a viewer's experience publisher matches and sends.
TELL_VIEWERS_OF_EXPERIENCE_LISTENERS = (
    '      {\n        id: "viewer asks",',
    '      {\n        id: "viewer sees experience listeners",\n        permission: "allow",\n'
    '        flows: ["egress"],\n        messages: ["declare_subscriber"],\n'
    '        key_exprs: ["hddpg/v1/*/experience/*"],\n      },\n'
    '      {\n        id: "viewer asks",',
)
VIEWERS_POLICY = (
    '{ rules: ["viewer asks", "viewer receives"], subjects: ["viewers"] },',
    '{ rules: ["viewer asks", "viewer receives", "viewer sees experience listeners"],\n'
    '        subjects: ["viewers"] },',
)
# The mistake these tests must catch: the viewers' ingress rule also letting them put.
LET_VIEWERS_PUT_EXPERIENCE = (
    'messages: ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],\n'
    '        key_exprs: ["hddpg/v1/*/metrics/**",',
    'messages: ["put", "declare_subscriber", "declare_liveliness_subscriber",'
    ' "liveliness_query"],\n'
    '        key_exprs: ["hddpg/v1/*/experience/*", "hddpg/v1/*/metrics/**",',
)
VIEWER_KNOWS = (TELL_VIEWERS_OF_EXPERIENCE_LISTENERS, VIEWERS_POLICY)


def viewer_experience_attempt(directory, opened, wait_until, edits):
    """A viewer identity that knows the learner listens puts experience, by publisher and
    by session put; returns what the learner received by the time the simulator's
    experience, put only after the router has answered the viewer, has arrived."""
    endpoint = acl_router(directory, opened, edits)
    client_file = str(CONFIGS / "client_usrpwd.json5")
    learner = opened.add(client(client_file, endpoint, "learner", "learner-secret"))
    sim = opened.add(client(client_file, endpoint, "sim", "sim-secret"))
    viewer = opened.add(client(client_file, endpoint, "viewer", "viewer-secret"))
    experience = "hddpg/v1/acl/experience/sim-0"
    got = queue.Queue()
    learner.declare_subscriber("hddpg/v1/acl/experience/*", got.put)
    sim_pub = sim.declare_publisher(experience)
    viewer_pub = viewer.declare_publisher(experience)
    wait_until(lambda: has_subscribers(sim_pub), what="the learner's subscription at the sim")
    wait_until(lambda: has_subscribers(viewer_pub), what="the learner's subscription at the viewer")
    viewer_pub.put(b"forged-by-viewer-publisher")  # a matched publisher: these are sent
    viewer.put(experience, b"forged-by-viewer-put")
    router_round_trip(viewer)  # the router has handled the viewer's puts: a forwarded one is
    sim_pub.put(b"sim-experience")  # queued to the learner before this
    return received_until(got, [(experience, b"sim-experience")])


VIEWER_FORGED = {b"forged-by-viewer-publisher", b"forged-by-viewer-put"}


def test_a_viewer_cannot_publish_experience_even_knowing_the_listener(
    credentials, wait_until, opened
):
    seen = viewer_experience_attempt(credentials, opened, wait_until, VIEWER_KNOWS)
    assert seen == [("hddpg/v1/acl/experience/sim-0", b"sim-experience")], seen


def test_the_viewer_check_sees_a_forgery_when_the_rules_let_it_through(
    credentials, wait_until, opened
):
    """The check above can fail: with the viewers' rule widened to put, the forgery arrives."""
    edits = (*VIEWER_KNOWS, LET_VIEWERS_PUT_EXPERIENCE)
    seen = viewer_experience_attempt(credentials, opened, wait_until, edits)
    assert {payload for _, payload in seen} >= VIEWER_FORGED, seen

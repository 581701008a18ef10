"""The optional OpenAI-compatible endpoint, against a real local HTTP server (no mocks)."""

from __future__ import annotations

import json
import pickle
import re
import socket
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from assemlm.bench.instructions import (
    THRESHOLD,
    Candidate,
    generate_candidates,
    judge,
    rejection_sample,
    rejection_sample_detail,
)
from assemlm.bench.llm import (
    ChatClient,
    LLMError,
    client_from_config,
    parse_lines,
    parse_score,
    relation_facts,
)
from assemlm.config import LLMConfig

# ------------------------------------------------------------------ a fake OpenAI-compatible server

FALSE_TPL = "The {m} goes under the {t}."  # false for every scene here (nothing is under)
TRUE_TPL = "Lower the {m} onto the {t}."  # true where the moving part rests on the target


class FakeLLM:
    """ThreadingHTTPServer on 127.0.0.1:0 serving POST /v1/chat/completions deterministically.

    Propose prompts (``Task: write``) get canned, decorated lines built from the part names
    and the first fact of the prompt: a header, a false-relation sentence, a true one, a
    duplicate and blank lines. Score prompts get ``score_for(instruction_text)``.
    ``mode``: ok | http500 | badjson | nochoices | slow | noscore.
    """

    def __init__(self, mode="ok", score_for=None, delay=1.5):
        self.mode = mode
        self.delay = delay
        self.score_for = score_for or (lambda text: "1.0")
        self.requests: list[dict] = []
        self._lock = threading.Lock()
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep pytest output quiet
                pass

            def do_POST(self):
                raw = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                try:
                    body = json.loads(raw)
                except ValueError:
                    body = None
                with fake._lock:
                    fake.requests.append({"path": self.path, "headers": dict(self.headers), "body": body})
                fake.handle(self, body)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()

    # ---------------------------------------------------------------- behaviour

    @staticmethod
    def _send(h, status, payload: bytes, ctype="application/json"):
        h.send_response(status)
        h.send_header("Content-Type", ctype)
        h.send_header("Content-Length", str(len(payload)))
        h.end_headers()
        try:
            h.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
            pass

    def handle(self, h, body):
        if h.path != "/v1/chat/completions":
            return self._send(h, 404, b'{"error": "not found"}')
        if self.mode == "http500":
            return self._send(h, 500, b'{"error": "boom"}')
        if self.mode == "badjson":
            return self._send(h, 200, b'{"choices": [ this is not json')
        if self.mode == "nochoices":
            return self._send(h, 200, b'{"object": "chat.completion"}')
        if self.mode == "slow":
            time.sleep(self.delay)
        prompt = body["messages"][-1]["content"]
        if "Task: write" in prompt:
            content = self.propose(prompt)
        elif self.mode == "noscore":
            content = "It is quite good."
        else:
            text = json.loads(re.search(r"^Instruction: (.*)$", prompt, re.M).group(1))
            content = self.score_for(text)
        reply = {
            "id": "fake-1",
            "object": "chat.completion",
            "model": body["model"],
            "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}],
        }
        return self._send(h, 200, json.dumps(reply).encode())

    @staticmethod
    def propose(prompt: str) -> str:
        m = re.search(r"^Moving part: (.*)$", prompt, re.M).group(1)
        fact = re.search(r"^- the .*? the ([a-z0-9 ]+)$", prompt, re.M)
        t = fact.group(1) if fact else re.search(r"^Fixed parts: ([^;\n]*)", prompt, re.M).group(1)
        if "vague:" in prompt:
            c = re.search(r"^Object category: (.*)$", prompt, re.M).group(1)
            return (
                f"1. Put the {m} under the {t}.\n"  # part-level and false
                f"2. \u201cAdd the next part of the {c}.\u201d\n"
            )
        false, true = FALSE_TPL.format(m=m, t=t), TRUE_TPL.format(m=m, t=t)
        return f"Here are the instructions:\n\n1. \"{false}\"\n  2) **{true}**\n- '{true}'\n\n   \n"


@pytest.fixture
def fake():
    srv = FakeLLM()
    yield srv
    srv.close()


@pytest.fixture
def serve():
    made = []

    def make(**kw):
        srv = FakeLLM(**kw)
        made.append(srv)
        return srv

    yield make
    for srv in made:
        srv.close()


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch):
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)


def score_requests(srv):
    return [r for r in srv.requests if "Task: write" not in r["body"]["messages"][-1]["content"]]


# ------------------------------------------------------------------ config and request shape


def test_client_from_config_off_and_on(monkeypatch):
    assert client_from_config(LLMConfig()) is None
    assert client_from_config(LLMConfig(url=None, model="m")) is None
    monkeypatch.delenv("ASSEMLM_TEST_KEY", raising=False)
    c = client_from_config(
        LLMConfig(url="http://127.0.0.1:9/v1/", model="m", api_key_env="ASSEMLM_TEST_KEY", timeout_s=3)
    )
    assert isinstance(c, ChatClient) and c.api_key is None and c.timeout_s == 3
    assert c.endpoint == "http://127.0.0.1:9/v1/chat/completions"
    assert c._client is None  # nothing created before the first request


def test_request_shape_and_auth(fake, stacked, monkeypatch):
    monkeypatch.setenv("ASSEMLM_TEST_KEY", "sk-test-123")
    cfg = LLMConfig(url=fake.url, model="fake-model", api_key_env="ASSEMLM_TEST_KEY")
    client = client_from_config(cfg)
    assert "sk-test" not in repr(client)
    client.propose(stacked, "precise", 2, seed=5)
    client.score("Place the lid on top of the base.", stacked)
    assert len(fake.requests) == 2
    for req in fake.requests:
        assert req["path"] == "/v1/chat/completions"
        assert req["headers"]["Authorization"] == "Bearer sk-test-123"
        body = req["body"]
        assert body["model"] == "fake-model"
        assert [m["role"] for m in body["messages"]] == ["system", "user"]
        assert all(isinstance(m["content"], str) and m["content"] for m in body["messages"])
    prop, score = (r["body"] for r in fake.requests)
    assert prop["seed"] == 5 and "seed" not in score and score["temperature"] == 0.0
    user = prop["messages"][-1]["content"]
    assert "Object category: storage box" in user and "Moving part: lid" in user
    assert "Fixed parts: post; base" in user
    assert "- the lid rests on top of the base" in user and "post" not in user.split("Facts")[1]
    assert "write 2 " in user
    assert 'Instruction: "Place the lid on top of the base."' in score["messages"][-1]["content"]
    client.close()

    monkeypatch.delenv("ASSEMLM_TEST_KEY")
    anon = client_from_config(cfg)
    anon.score("Place the lid on top of the base.", stacked)
    assert "Authorization" not in fake.requests[-1]["headers"]
    anon.close()


def test_relation_facts(stacked, side_by_side):
    assert relation_facts(stacked) == ["the lid touches the base", "the lid rests on top of the base"]
    assert "the cube is to the left of the tower" in relation_facts(side_by_side)


# ------------------------------------------------------------------ parsing


def test_propose_parses_lines(fake, stacked, chair):
    with ChatClient(fake.url, "fake-model") as client:
        cands = client.propose(stacked, "precise", 4)
        assert [c.text for c in cands] == ["The lid goes under the base.", "Lower the lid onto the base."]
        assert all(c.family == "llm" and c.kind == "precise" for c in cands)
        assert len(client.propose(stacked, "precise", 1)) == 1
        assert client.propose(stacked, "precise", 0) == []
        vague = client.propose(chair, "vague", 2)
        assert [c.text for c in vague] == ["Put the seat under the front left leg.", "Add the next part of the chair."]
        assert all(c.kind == "vague" for c in vague)


def test_parse_lines_and_score_units():
    content = (
        "<think>1. Insert it anywhere.</think>\nSure! Here you go:\n"
        "1. Place the lid on the base.\n2) 'Place the lid on the base'\n"
        "* \u201cSet the lid onto the base.\u201d\n#3: `The lid sits on the base.`\n\n  \n42\n"
    )
    assert parse_lines(content) == [
        "Place the lid on the base.",
        "Set the lid onto the base.",
        "The lid sits on the base.",
    ]
    assert parse_lines(content, 2) == ["Place the lid on the base.", "Set the lid onto the base."]
    assert parse_score("0.85") == 0.85
    assert parse_score("Score: 1") == 1.0
    assert parse_score("8/10 - mostly clear") == pytest.approx(0.8)
    assert parse_score("80%") == pytest.approx(0.8)
    assert parse_score("8 out of 10") == pytest.approx(0.8)
    assert parse_score("<think>maybe 7</think>\n0.4") == 0.4
    assert parse_score("Excellent.") is None
    assert parse_score("7") is None  # outside [0, 1]
    assert parse_score("-0.5") is None


def test_score_parsed_and_unparseable(serve, stacked):
    srv = serve(score_for=lambda text: "Rating: 0.75 (clear)")
    assert ChatClient(srv.url, "m").score("Place the lid on top of the base.", stacked) == 0.75
    bad = serve(mode="noscore")
    with pytest.raises(LLMError, match=re.escape(bad.url)) as ei:
        ChatClient(bad.url, "m").score("Place the lid on top of the base.", stacked)
    assert "no score" in str(ei.value)


# ------------------------------------------------------------------ rejection sampling with the LLM


def test_false_llm_candidate_scores_zero(fake, stacked):
    """The fake LLM rates everything 1.0; the planted false proposal still ends at 0."""
    client = ChatClient(fake.url, "fake-model")
    false = FALSE_TPL.format(m="lid", t="base")
    assert judge(false, stacked) == 0.0 and client.score(false, stacked) == 1.0
    n_before = len(fake.requests)
    res = rejection_sample_detail(stacked, np.random.default_rng(3), 60, llm=client, llm_candidates=2)
    drawn_false = [s for c, s in res.scored if c.text == false]
    assert drawn_false and all(c.family == "llm" for c, _ in res.scored if c.text == false)
    assert all(s == 0.0 for s in drawn_false)
    assert res.best is not None and res.best.text != false
    # rejections count LLM candidates like any other
    assert res.n_rejected == sum(s < THRESHOLD for _, s in res.scored)
    assert res.n_rejected >= len(drawn_false)
    # one propose call + one score call per distinct drawn text whose rule score is > 0
    asked = {(c.text, c.kind) for c, _ in res.scored if judge(c, stacked) > 0}
    assert set(res.llm_scores) == asked
    assert len(fake.requests) - n_before == 1 + len(asked)
    # final score = min(rule, llm) = rule here
    for c, s in res.scored:
        assert s == pytest.approx(judge(c, stacked))


def test_true_llm_candidate_wins(serve, stacked):
    """The LLM rates its own proposals 1.0 and the templates 0.3: a true proposal wins, a
    template keeps min(rule, 0.3) and is rejected."""
    mine = {FALSE_TPL.format(m="lid", t="base"), TRUE_TPL.format(m="lid", t="base")}
    srv = serve(score_for=lambda text: "1.0" if text in mine else "0.3")
    client = ChatClient(srv.url, "fake-model")
    res = rejection_sample_detail(stacked, np.random.default_rng(11), 40, llm=client)
    true = TRUE_TPL.format(m="lid", t="base")
    assert res.best == Candidate(true, "precise", "llm")
    assert res.score == pytest.approx(judge(true, stacked)) and res.score >= THRESHOLD
    for c, s in res.scored:
        assert s == pytest.approx(min(judge(c, stacked), 1.0 if c.text in mine else 0.3))
    assert res.n_rejected == sum(s < THRESHOLD for _, s in res.scored) > 0
    # reproducible: same seed, same endpoint -> same result
    again = rejection_sample(stacked, np.random.default_rng(11), 40, llm=client)
    assert again == (true, res.score, res.n_rejected)


def test_llm_cannot_rescue_vague_false_claim(fake, chair):
    client = ChatClient(fake.url, "fake-model")
    res = rejection_sample_detail(chair, np.random.default_rng(0), 30, kind="vague", llm=client)
    llm_scored = {c.text: s for c, s in res.scored if c.family == "llm"}
    assert llm_scored.get("Put the seat under the front left leg.", 0.0) == 0.0
    assert res.best is not None and "chair" in res.best.text and res.score >= THRESHOLD


def test_client_pickles_without_its_connection(fake, stacked):
    client = ChatClient(fake.url, "fake-model", api_key="k")
    client.score("Place the lid on top of the base.", stacked)
    assert client._client is not None
    clone = pickle.loads(pickle.dumps(client))
    assert clone._client is None and clone.api_key == "k"
    assert clone.score("Place the lid on top of the base.", stacked) == 1.0


# ------------------------------------------------------------------ offline: unchanged, no network


def _reference_offline(geometry, rng, n_candidates, kind, threshold=THRESHOLD):
    """The offline sampler's documented draw order, written out independently."""
    pool = generate_candidates(geometry, kind)
    fams: dict[str, list[Candidate]] = {}
    for c in pool:
        fams.setdefault(c.family, []).append(c)
    names = list(fams)
    best, best_s, n_rej, scored = None, 0.0, 0, []
    for _ in range(n_candidates):
        fam = fams[names[int(rng.integers(len(names)))]]
        cand = fam[int(rng.integers(len(fam)))]
        s = judge(cand, geometry)
        scored.append((cand, s))
        if s < threshold:
            n_rej += 1
        elif s > best_s:
            best, best_s = cand, s
    return (best.text if best else None), best_s, n_rej, scored


_EVENTS: list[str] = []
_WATCH = threading.Event()


def _audit(event, args):
    if _WATCH.is_set() and event.startswith("socket."):
        _EVENTS.append(event)


sys.addaudithook(_audit)


@pytest.mark.parametrize("scene", ["stacked", "chair", "side_by_side"])
def test_offline_unchanged_and_no_sockets(scene, request, fake):
    g = request.getfixturevalue(scene)
    _EVENTS.clear()
    _WATCH.set()
    try:
        out = []
        for seed in range(4):
            for kind in ("precise", "vague"):
                a = rejection_sample(g, np.random.default_rng(seed), 24, kind)
                b = rejection_sample(g, np.random.default_rng(seed), 24, kind, llm=None)
                d = rejection_sample_detail(g, np.random.default_rng(seed), 24, kind, llm=None, llm_candidates=5)
                out.append((a, b, d, seed, kind))
    finally:
        _WATCH.clear()
    assert _EVENTS == []  # no socket was created, let alone connected
    assert fake.requests == []
    for a, b, d, seed, kind in out:
        ref = _reference_offline(g, np.random.default_rng(seed), 24, kind)
        assert pickle.dumps(a) == pickle.dumps(b) == pickle.dumps(ref[:3])
        assert d.scored == ref[3] and d.llm_scores == {}


def test_audit_hook_sees_sockets(fake, stacked):
    """Guard for the test above: the hook does notice a real request."""
    _EVENTS.clear()
    _WATCH.set()
    try:
        ChatClient(fake.url, "m").score("Place the lid on top of the base.", stacked)
    finally:
        _WATCH.clear()
    assert "socket.connect" in _EVENTS


# ------------------------------------------------------------------ failures are loud


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_connection_refused_names_url(stacked):
    url = f"http://127.0.0.1:{_closed_port()}/v1"
    client = ChatClient(url, "m", timeout_s=5)
    with pytest.raises(LLMError, match=re.escape(f"{url}/chat/completions")) as ei:
        client.propose(stacked, "precise", 2)
    assert "connection failed" in str(ei.value)
    with pytest.raises(LLMError, match=re.escape(url)):  # not silently offline
        rejection_sample(stacked, np.random.default_rng(0), 8, llm=client)


@pytest.mark.parametrize(
    "mode, problem", [("http500", "HTTP 500"), ("badjson", "malformed JSON"), ("nochoices", "no 'choices'")]
)
def test_bad_responses(serve, stacked, mode, problem):
    srv = serve(mode=mode)
    client = ChatClient(srv.url, "m")
    with pytest.raises(LLMError, match=re.escape(srv.url)) as ei:
        client.score("Place the lid on top of the base.", stacked)
    assert problem in str(ei.value)
    with pytest.raises(LLMError, match=re.escape(problem)):
        rejection_sample_detail(stacked, np.random.default_rng(0), 8, llm=client)


def test_timeout(serve, stacked):
    srv = serve(mode="slow", delay=1.5)
    client = ChatClient(srv.url, "m", timeout_s=0.3)
    t0 = time.perf_counter()
    with pytest.raises(LLMError, match="timed out") as ei:
        client.propose(stacked, "precise", 2)
    assert srv.url in str(ei.value) and time.perf_counter() - t0 < 1.4

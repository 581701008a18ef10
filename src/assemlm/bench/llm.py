"""Optional OpenAI-compatible chat endpoint: an extra instruction generator and judge.

Off by default (``bench.instructions.llm.url: null``): :func:`client_from_config` then returns
``None`` and nothing in the pipeline imports or opens anything network-related. When it is
on, :class:`ChatClient` posts OpenAI chat-completions JSON (``model``, ``messages``,
``temperature``, ``n``, ``seed`` when given) to ``{url}/chat/completions`` with a lazily
created synchronous ``httpx.Client``:

- :meth:`ChatClient.propose` gives the model the step's part names, the object category and
  the step's *computed* relations in words (see :func:`relation_facts`) and asks for ``n``
  short instructions of a kind (precise: moving part, target part, relation; vague:
  category-level), one per line. The lines are parsed robustly (numbering, bullets, quotes
  and markdown emphasis stripped, header lines / empties / duplicates dropped) into
  :class:`~assemlm.bench.instructions.Candidate` objects of family ``"llm"``.
- :meth:`ChatClient.score` asks the model to rate one instruction's correctness and clarity
  against the same facts and parses the first number of the reply (``0.8``, ``8/10``,
  ``80%``) into [0, 1].

The rule judge stays in charge: :func:`~assemlm.bench.instructions.rejection_sample_detail`
uses ``min(rule score, llm score)``, so the LLM can lower a score but never rescue a
candidate whose claim is false for the geometry.

Every failure (connection refused, timeout, non-200 status, malformed JSON, a reply without
a usable number) raises :class:`LLMError` naming the endpoint URL and the problem: a user
who turned the endpoint on gets a loud failure, never a silent offline fallback.
"""

from __future__ import annotations

import json
import os
import re
from typing import TYPE_CHECKING, Any

from assemlm.bench.instructions import (
    Candidate,
    StepGeometry,
    category_spoken,
    spoken_name,
)

if TYPE_CHECKING:  # pragma: no cover
    import httpx

    from assemlm.config import LLMConfig

FAMILY = "llm"
MAX_LINE_CHARS = 300

SYSTEM_PROMPT = (
    "You write and grade short assembly instructions for a 3D part-assembly benchmark. "
    "Use only the facts you are given about the parts; never invent a relation."
)

_RELATION_WORDS = {
    "on_top_of": "rests on top of",
    "under": "sits under",
    "into": "goes into",
    "around": "fits around",
    "in_front_of": "is in front of",
    "behind": "is behind",
    "attached_to": "touches",
}

_KIND_RULES = {
    "precise": (
        "precise: it names the moving part, one target part from the facts and the "
        "relation between them, exactly as stated in the facts"
    ),
    "vague": (
        "vague: it is category-level, naming the object category ({c}) but no specific "
        "part and no part-level spatial relation"
    ),
}


class LLMError(RuntimeError):
    """The chat endpoint could not be used (the message names the URL and the problem)."""


# ----------------------------------------------------------------------------- prompts


def relation_facts(geometry: StepGeometry) -> list[str]:
    """The step's computed relations as short sentences ("the lid rests on top of the base")."""
    m = spoken_name(geometry.moving_name)
    out: list[str] = []
    for r in geometry.relations:
        if r.kind == "beside":
            verb = f"is to the {r.side} of"
        else:
            verb = _RELATION_WORDS.get(r.kind, r.kind.replace("_", " "))
        fact = f"the {m} {verb} the {spoken_name(r.target_part)}"
        if fact not in out:
            out.append(fact)
    return out


def _step_block(geometry: StepGeometry) -> str:
    facts = relation_facts(geometry) or ["(none: the moving part touches no fixed part)"]
    fixed = "; ".join(spoken_name(n) for n in geometry.fixed_names) or "(none)"
    return "\n".join(
        [
            f"Object category: {category_spoken(geometry.category)}",
            f"Moving part: {spoken_name(geometry.moving_name)}",
            f"Fixed parts: {fixed}",
            "Facts (computed from the geometry, all true):",
            *(f"- {f}" for f in facts),
        ]
    )


def _kind_rule(kind: str, geometry: StepGeometry) -> str:
    if kind not in _KIND_RULES:
        raise ValueError(f"kind must be 'precise' or 'vague', got {kind!r}")
    return _KIND_RULES[kind].format(c=category_spoken(geometry.category))


def propose_messages(geometry: StepGeometry, kind: str, n: int) -> list[dict[str, str]]:
    user = "\n".join(
        [
            _step_block(geometry),
            "",
            f"Task: write {n} different short instructions for this assembly step.",
            f"Each instruction must be {_kind_rule(kind, geometry)}.",
            "Answer with the instructions only, one per line, without numbering or commentary.",
        ]
    )
    return [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user}]


def score_messages(text: str, geometry: StepGeometry, kind: str) -> list[dict[str, str]]:
    user = "\n".join(
        [
            _step_block(geometry),
            "",
            f"Instruction kind: {_kind_rule(kind, geometry)}.",
            f"Instruction: {json.dumps(text)}",
            "",
            "Task: rate this instruction from 0 to 1 for correctness (everything it states agrees "
            "with the facts) and clarity (it is unambiguous which parts are meant).",
            "Reply with a single number between 0 and 1 and nothing else.",
        ]
    )
    return [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user}]


# ----------------------------------------------------------------------------- parsing

_THINK = re.compile(r"<think>.*?</think>", re.S | re.I)
_LEAD = re.compile(r"^\s*(?:[-*+\u2022\u2013\u2014>]+|\(?\d{1,3}\s*[.):\]]|\(?[a-z][.)]\s|#+\s*\d*[.):]?)\s*", re.I)
_QUOTES = "\"'`\u201c\u201d\u2018\u2019\u00ab\u00bb"
_NUMBER = re.compile(
    r"(?<![\w.])([-+]?(?:\d+(?:\.\d*)?|\.\d+))"  # the number
    r"\s*(%|/\s*(\d+(?:\.\d+)?)|out of\s+(\d+(?:\.\d+)?))?",  # an optional scale
    re.I,
)


def _strip_think(text: str) -> str:
    text = _THINK.sub("", text)
    if "</think>" in text.lower():  # an unclosed reasoning prefix: keep what follows it
        text = re.split(r"</think>", text, flags=re.I)[-1]
    return text


def parse_lines(content: str, n: int | None = None) -> list[str]:
    """Instruction lines from a reply: numbering, bullets, quotes and ``**`` stripped;
    empties, header lines (ending in ``:``), over-long lines and duplicates
    (case/space-insensitive) dropped; at most ``n``."""
    out: list[str] = []
    seen: set[str] = set()
    for raw in _strip_think(content).splitlines():
        line = raw.strip().replace("**", "").replace("__", "")
        prev = None
        while prev != line:  # "1. - 'text'" -> "text"
            prev = line
            line = _LEAD.sub("", line, count=1).strip()
            line = line.strip(_QUOTES).strip()
        line = re.sub(r"\s+", " ", line)
        if not line or line.endswith(":") or len(line) > MAX_LINE_CHARS:
            continue
        if not re.search(r"[A-Za-z]", line):
            continue
        key = line.lower().rstrip(".!")
        if key in seen:
            continue
        seen.add(key)
        out.append(line)
        if n is not None and len(out) >= n:
            break
    return out


def parse_score(content: str) -> float | None:
    """The first number of a reply as a score in [0, 1] (``8/10`` and ``80%`` are scaled);
    ``None`` when there is no number or it falls outside [0, 1]."""
    m = _NUMBER.search(_strip_think(content))
    if m is None:
        return None
    value = float(m.group(1))
    if m.group(2):
        if m.group(2) == "%":
            value /= 100.0
        else:
            denom = float(m.group(3) or m.group(4))
            if denom <= 0:
                return None
            value /= denom
    if not 0.0 <= value <= 1.0:
        return None
    return value


# ----------------------------------------------------------------------------- client


class ChatClient:
    """A minimal OpenAI-compatible chat-completions client (``{url}/chat/completions``).

    ``url`` is the API base (``http://127.0.0.1:8000/v1``). The ``httpx.Client`` is created
    on the first request, so constructing a client (or pickling it to a worker process:
    the connection pool is not pickled) opens nothing.
    """

    def __init__(
        self,
        url: str,
        model: str,
        api_key: str | None = None,
        timeout_s: float = 30,
        *,
        temperature: float = 0.8,
        seed: int | None = None,
    ):
        if not url:
            raise ValueError("ChatClient needs a base url")
        if not model:
            raise ValueError("ChatClient needs a model name")
        self.url = url.rstrip("/")
        self.model = model
        self.api_key = api_key or None
        self.timeout_s = float(timeout_s)
        self.temperature = float(temperature)
        self.seed = seed
        self._client: httpx.Client | None = None

    @property
    def endpoint(self) -> str:
        return f"{self.url}/chat/completions"

    def __repr__(self) -> str:  # never shows the key
        return f"ChatClient(url={self.url!r}, model={self.model!r})"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_client"] = None
        return state

    def _http(self) -> httpx.Client:
        if self._client is None:
            import httpx

            headers = {"Content-Type": "application/json"}
            if self.api_key:
                headers["Authorization"] = f"Bearer {self.api_key}"
            self._client = httpx.Client(timeout=self.timeout_s, headers=headers)
        return self._client

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> ChatClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _fail(self, problem: str) -> LLMError:
        return LLMError(f"LLM endpoint {self.endpoint} (model {self.model!r}): {problem}")

    def chat(
        self, messages: list[dict[str, str]], *, temperature: float | None = None, seed: int | None = None, n: int = 1
    ) -> list[str]:
        """POST one chat completion; the ``n`` choices' message contents."""
        import httpx

        body: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "temperature": self.temperature if temperature is None else float(temperature),
            "n": int(n),
        }
        seed = self.seed if seed is None else seed
        if seed is not None:
            body["seed"] = int(seed)
        try:
            resp = self._http().post(self.endpoint, json=body)
        except httpx.TimeoutException as exc:
            raise self._fail(f"timed out after {self.timeout_s:g} s ({type(exc).__name__})") from exc
        except httpx.ConnectError as exc:
            raise self._fail(f"connection failed ({exc or type(exc).__name__})") from exc
        except httpx.HTTPError as exc:
            raise self._fail(f"request failed ({type(exc).__name__}: {exc})") from exc
        if resp.status_code != 200:
            snippet = resp.text[:300].strip()
            raise self._fail(f"HTTP {resp.status_code} {resp.reason_phrase}" + (f": {snippet}" if snippet else ""))
        try:
            data = resp.json()
        except ValueError as exc:
            raise self._fail(f"malformed JSON in the response ({resp.text[:120]!r})") from exc
        return self._contents(data)

    def _contents(self, data: Any) -> list[str]:
        choices = data.get("choices") if isinstance(data, dict) else None
        if not isinstance(choices, list) or not choices:
            raise self._fail(f"malformed response: no 'choices' ({str(data)[:120]!r})")
        out = []
        for ch in choices:
            msg = ch.get("message") if isinstance(ch, dict) else None
            content = msg.get("content") if isinstance(msg, dict) else None
            if isinstance(content, list):  # content parts
                content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
            if not isinstance(content, str):
                raise self._fail(f"malformed response: a choice has no message content ({str(ch)[:120]!r})")
            out.append(content)
        return out

    # ------------------------------------------------------------------ the two uses

    def propose(self, geometry: StepGeometry, kind: str, n: int, *, seed: int | None = None) -> list[Candidate]:
        """Up to ``n`` candidates of ``kind`` (family ``"llm"``), one chat call."""
        if n <= 0:
            return []
        contents = self.chat(propose_messages(geometry, kind, n), seed=seed)
        return [Candidate(t, kind, FAMILY) for t in parse_lines("\n".join(contents), n)]

    def score(
        self, text: Candidate | str, geometry: StepGeometry, *, kind: str | None = None, seed: int | None = None
    ) -> float:
        """The model's [0, 1] rating of an instruction against the step's facts
        (temperature 0); an unusable reply raises :class:`LLMError`."""
        if isinstance(text, Candidate):
            kind = kind or text.kind
            text = text.text
        kind = kind or "precise"
        content = self.chat(score_messages(text, geometry, kind), temperature=0.0, seed=seed)[0]
        value = parse_score(content)
        if value is None:
            raise self._fail(f"no score in [0, 1] in the reply {content[:120]!r}")
        return value


def client_from_config(cfg: LLMConfig) -> ChatClient | None:
    """``None`` when ``cfg.url`` is None (offline); else a client whose key comes from the
    environment variable named by ``cfg.api_key_env`` (optional: unset -> no auth header)."""
    if cfg.url is None:
        return None
    key = os.environ.get(cfg.api_key_env) if cfg.api_key_env else None
    return ChatClient(cfg.url, cfg.model, api_key=key or None, timeout_s=cfg.timeout_s)

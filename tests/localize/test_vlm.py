"""The VLM client against a real HTTP server on loopback, through the real openai client."""

from __future__ import annotations

import base64
import json
import socket
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("openai")

from chat_server import ChatServer, Reply, error_body  # noqa: E402

from byovla_jax.localize import vlm  # noqa: E402

GOOD = json.dumps(
    {"not_relevant_objects": ["Blue cup", "towel"], "not_relevant_backgrounds": ["yellow tiles"]}
)


@pytest.fixture
def image():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(23, 31, 3), dtype=np.uint8)


def make_client(server_url: str, **kwargs) -> vlm.VlmClient:
    opts = dict(
        model="test-model",
        api_key="sk-test-secret",
        request_timeout_s=2.0,
        total_timeout_s=5.0,
        max_attempts=3,
        backoff_s=0.01,
        max_backoff_s=0.05,
    )
    opts.update(kwargs)
    return vlm.VlmClient(base_url=server_url, **opts)


def test_good_answer_and_request_carries_exemplars_and_image(image):
    exemplars = vlm.load_exemplars()
    assert len(exemplars) == 5
    with ChatServer([Reply(GOOD)]) as server:
        proposal = make_client(server.base_url).propose(image, "put the carrot on the plate")
    assert proposal.objects == ("blue cup", "towel")
    assert proposal.backgrounds == ("yellow tiles",)

    (req,) = server.requests
    assert req["model"] == "test-model"
    assert req["response_format"] == {"type": "json_object"}
    system, user = req["messages"]
    assert system["role"] == "system" and "robot" in system["content"]
    parts = user["content"]
    texts = [p["text"] for p in parts if p["type"] == "text"]
    urls = [p["image_url"]["url"] for p in parts if p["type"] == "image_url"]
    # K exemplars (task + lists, then image), then the query task, the query image, the ask.
    assert len(urls) == len(exemplars) + 1
    for i, ex in enumerate(exemplars):
        assert f"Example {i + 1}. Task: '{ex.task}'" in texts[i]
        assert all(name in texts[i] for name in ex.objects + ex.backgrounds)
        assert base64.b64decode(urls[i].split(",", 1)[1]) == ex.image
    assert "put the carrot on the plate" in texts[-2]
    assert "not_relevant_objects" in texts[-1] and "not_relevant_backgrounds" in texts[-1]
    assert urls[-1].startswith("data:image/png;base64,")
    sent = cv2.imdecode(np.frombuffer(base64.b64decode(urls[-1].split(",", 1)[1]), np.uint8), 1)
    np.testing.assert_array_equal(cv2.cvtColor(sent, cv2.COLOR_BGR2RGB), image)
    # The key travels only in the Authorization header, not in the body.
    assert "sk-test-secret" not in json.dumps(req)


def test_fenced_answer_with_prose(image):
    text = (
        "Here are the lists you asked for:\n```json\n"
        '{"not_relevant_objects": ["Towel.", "towel", "", "  "], '
        '"not_relevant_backgrounds": ["wall", "towel"]}\n```\nHope this helps!'
    )
    with ChatServer([Reply(text)]) as server:
        proposal = make_client(server.base_url).propose(image, "pick up the cup")
    # Case and dots normalised, empties and duplicates dropped, an object is not a background.
    assert proposal == vlm.Proposal(("towel",), ("wall",))


def test_malformed_json_is_retried_then_reported(image):
    with ChatServer([Reply('{"not_relevant_objects": ["cup", ')]) as server:
        client = make_client(server.base_url)
        with pytest.raises(vlm.VlmResponseError, match="no usable answer"):
            client.propose(image, "pick up the cup")
    assert len(server.requests) == 3  # bounded by max_attempts


def test_malformed_then_good(image):
    with ChatServer([Reply("I cannot see the image."), Reply(GOOD)]) as server:
        proposal = make_client(server.base_url).propose(image, "pick up the cup")
    assert proposal.objects == ("blue cup", "towel")
    assert len(server.requests) == 2


def test_missing_key_names_it(image):
    with ChatServer([Reply('{"not_relevant_objects": ["cup"]}')]) as server:
        with pytest.raises(vlm.VlmResponseError, match="not_relevant_backgrounds"):
            make_client(server.base_url, max_attempts=1).propose(image, "pick up the cup")


def test_500_then_success(image):
    replies = [Reply(status=500, body=error_body("boom", 500)), Reply(GOOD)]
    with ChatServer(replies) as server:
        proposal = make_client(server.base_url).propose(image, "pick up the cup")
    assert proposal.backgrounds == ("yellow tiles",)
    assert len(server.requests) == 2


def test_429_honours_retry_after_then_succeeds(image):
    busy = Reply(status=429, body=error_body("slow down", 429), headers={"retry-after": "0.2"})
    with ChatServer([busy, Reply(GOOD)]) as server:
        start = time.monotonic()
        proposal = make_client(server.base_url, max_backoff_s=1.0).propose(image, "pick up")
        elapsed = time.monotonic() - start
    assert proposal.objects == ("blue cup", "towel")
    assert len(server.requests) == 2
    assert elapsed >= 0.2  # waited as the server asked


def test_429_forever_gives_up(image):
    busy = Reply(status=429, body=error_body("slow down", 429))
    with ChatServer([busy]) as server:
        with pytest.raises(vlm.VlmError, match="429"):
            make_client(server.base_url).propose(image, "pick up the cup")
    assert len(server.requests) == 3


def test_hang_times_out_within_overall_limit(image):
    with ChatServer([Reply(GOOD, delay_s=3.0)]) as server:
        client = make_client(
            server.base_url, request_timeout_s=0.3, total_timeout_s=0.8, max_attempts=5
        )
        start = time.monotonic()
        with pytest.raises(vlm.VlmTimeoutError, match="did not answer in time"):
            client.propose(image, "pick up the cup")
        assert time.monotonic() - start < 2.0


def test_no_server_is_a_clear_error(image):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    client = make_client(f"http://127.0.0.1:{port}/v1")
    with pytest.raises(vlm.VlmUnreachableError, match=f"127.0.0.1:{port}"):
        client.propose(image, "pick up the cup")


def test_response_format_rejected_falls_back(image):
    rejected = Reply(status=400, body=error_body("response_format is not supported", 400))
    with ChatServer([rejected, Reply(GOOD)]) as server:
        client = make_client(server.base_url, max_attempts=1)
        proposal = client.propose(image, "pick up the cup")
    assert proposal.objects == ("blue cup", "towel")
    first, second = server.requests
    assert "response_format" in first and "response_format" not in second


def test_wrong_key_is_not_retried(image):
    with ChatServer([Reply(status=401, body=error_body("bad key", 401))]) as server:
        with pytest.raises(vlm.VlmError, match="refused the API key") as info:
            make_client(server.base_url).propose(image, "pick up the cup")
    assert len(server.requests) == 1
    assert "sk-test-secret" not in str(info.value)


def test_cache_hits_skip_the_server(image, tmp_path):
    with ChatServer([Reply(GOOD)]) as server:
        client = make_client(server.base_url, cache_dir=tmp_path)
        first = client.propose(image, "pick up the cup")
        again = client.propose(image, "pick up the cup")
        assert len(server.requests) == 1 and again == first
        other = image.copy()
        other[0, 0, 0] ^= 1
        client.propose(other, "pick up the cup")  # another image: asked again
        client.propose(image, "wipe the table")  # another instruction: asked again
        assert len(server.requests) == 3
        other_model = make_client(server.base_url, cache_dir=tmp_path, model="other")
        other_model.propose(image, "pick up the cup")
        assert len(server.requests) == 4
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 4
    assert all("sk-test-secret" not in f.read_text() for f in files)
    # A fresh client reads the answers back without any server.
    reloaded = make_client("http://127.0.0.1:9/v1", cache_dir=tmp_path).propose(
        image, "pick up the cup"
    )
    assert reloaded == first


def test_corrupt_cache_entry_is_asked_again(image, tmp_path):
    with ChatServer([Reply(GOOD)]) as server:
        client = make_client(server.base_url, cache_dir=tmp_path)
        (tmp_path / f"{client.cache_key(image, 'pick up')}.json").write_text('{"not_relev')
        assert client.propose(image, "pick up").objects == ("blue cup", "towel")
        assert len(server.requests) == 1
        assert client.propose(image, "pick up").objects == ("blue cup", "towel")
        assert len(server.requests) == 1  # the entry was rewritten


def test_env_configuration_and_repr_hides_key(monkeypatch):
    monkeypatch.setenv(vlm.ENV_BASE_URL, "http://127.0.0.1:9/v1")
    monkeypatch.setenv(vlm.ENV_MODEL, "env-model")
    monkeypatch.setenv(vlm.ENV_API_KEY, "sk-env-secret")
    client = vlm.VlmClient(exemplars=())
    assert client.model == "env-model" and client.base_url == "http://127.0.0.1:9/v1"
    assert "sk-env-secret" not in repr(client)


def test_missing_key_for_openai_is_a_clear_error(monkeypatch):
    for name in (vlm.ENV_BASE_URL, vlm.ENV_API_KEY, "OPENAI_BASE_URL", "OPENAI_API_KEY"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match="no API key"):
        vlm.VlmClient(exemplars=())


def test_bad_inputs_are_value_errors(image):
    client = make_client("http://127.0.0.1:9/v1")
    with pytest.raises(ValueError):
        client.propose(image.astype(np.float32), "pick up the cup")
    with pytest.raises(ValueError, match="instruction"):
        client.propose(image, "  ")


@pytest.mark.parametrize(
    "text, objects, backgrounds",
    [
        ('{"not_relevant_objects": [], "not_relevant_backgrounds": []}', (), ()),
        (
            '{"not_relevant_objects": ["Café table"], "not_relevant_backgrounds": []}',
            ("cafe table",),
            (),
        ),
        (
            "not_relevant_objects: ['pan', 'lid']\nnot_relevant_backgrounds: ['stove']",
            ("pan", "lid"),
            ("stove",),
        ),
        (
            '{"not_relevant_objects": "pan, lid and spoon", "not_relevant_backgrounds": ["wall"]}',
            ("pan", "lid", "spoon"),
            ("wall",),
        ),
        (
            'noise {"a": 1} {"not_relevant_objects": ["a very long description of a thing here"],'
            ' "not_relevant_backgrounds": [null, "sink"]}',
            (),
            ("sink",),
        ),
    ],
)
def test_parse_tolerates(text, objects, backgrounds):
    assert vlm.parse_proposal(text) == vlm.Proposal(objects, backgrounds)


@pytest.mark.parametrize(
    "text",
    [None, "", "{", '{"not_relevant_objects": 3, "not_relevant_backgrounds": []}', "[[[[" * 5000],
)
def test_parse_rejects_with_vlm_error(text):
    with pytest.raises(vlm.VlmResponseError):
        vlm.parse_proposal(text)


def test_exemplar_files_validate(tmp_path):
    (tmp_path / "exemplars.json").write_text(json.dumps({"exemplars": [{"task": "x"}]}))
    with pytest.raises(ValueError, match="entry 0: missing image"):
        vlm.load_exemplars(tmp_path)
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((5, 7, 3), np.uint8))
    entry = {
        "image": "a.png",
        "task": "t",
        "not_relevant_objects": ["Cup"],
        "not_relevant_backgrounds": ["cup", "wall"],
    }
    (tmp_path / "exemplars.json").write_text(json.dumps({"exemplars": [entry]}))
    (ex,) = vlm.load_exemplars(tmp_path)
    assert ex.mime == "image/png" and ex.objects == ("cup",) and ex.backgrounds == ("wall",)
    entry["image"] = "missing.jpg"
    (tmp_path / "exemplars.json").write_text(json.dumps({"exemplars": [entry]}))
    with pytest.raises(ValueError, match="not found"):
        vlm.load_exemplars(tmp_path)


def test_default_exemplars_are_real_frames():
    for ex in vlm.load_exemplars():
        frame = cv2.imdecode(np.frombuffer(ex.image, np.uint8), cv2.IMREAD_COLOR)
        assert frame.shape == (64, 64, 3) and frame.std() > 10  # a real photo, not a blank
        assert ex.task and ex.objects and ex.backgrounds and "bridge_debug" in ex.source


@pytest.mark.slow
def test_command_line_prints_the_lists(tmp_path):
    import os
    import pathlib
    import subprocess
    import sys

    answer = json.dumps({"not_relevant_objects": ["cup"], "not_relevant_backgrounds": ["wall"]})
    image = vlm.DEFAULT_EXEMPLAR_DIR / "bridge_ep00.jpg"
    repo = pathlib.Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(repo), "MY_VLM_KEY": "sk-cli-secret"}
    with ChatServer([Reply(answer)]) as server:
        args = ["--image", str(image), "--instruction", "put cup in sink", "--model", "m"]
        args += ["--base_url", server.base_url, "--api_key_env", "MY_VLM_KEY"]
        args += ["--cache_dir", str(tmp_path)]
        run = subprocess.run(
            [sys.executable, str(repo / "experiments" / "query_vlm.py"), *args],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == json.loads(answer)
    assert "sk-cli-secret" not in run.stdout + run.stderr
    assert len(list(tmp_path.glob("*.json"))) == 1


@pytest.mark.network
def test_real_server_from_environment():
    import os

    if not os.environ.get(vlm.ENV_BASE_URL) and not os.environ.get(vlm.ENV_API_KEY):
        pytest.skip(
            f"set ${vlm.ENV_BASE_URL} (and ${vlm.ENV_MODEL}, ${vlm.ENV_API_KEY} as needed) "
            "to query a real OpenAI-compatible vision model"
        )
    *shots, frame = vlm.load_exemplars()  # query a real frame that is not among the shots
    client = vlm.VlmClient(exemplars=shots, total_timeout_s=120.0)
    image = cv2.cvtColor(cv2.imdecode(np.frombuffer(frame.image, np.uint8), 1), cv2.COLOR_BGR2RGB)
    image = cv2.resize(image, (256, 256), interpolation=cv2.INTER_CUBIC)
    proposal = client.propose(image, "put carrot on plate")
    assert proposal.objects or proposal.backgrounds
    assert "carrot" not in proposal.objects


# ---------------------------------------------------------------------------------------
# The deadline: a robot waits for this answer at episode start


def _hanging_client(server, **kwargs):
    return vlm.VlmClient("test-model", server.base_url, "sk-test", exemplars=(), **kwargs)


def test_default_deadline_suits_a_robot(monkeypatch):
    monkeypatch.delenv(vlm.ENV_TIMEOUT_S, raising=False)
    client = vlm.VlmClient("m", "http://127.0.0.1:9/v1", "sk-test", exemplars=())
    assert client.total_timeout_s == vlm.DEFAULT_TOTAL_TIMEOUT_S <= 30.0
    assert client.request_timeout_s < client.total_timeout_s
    monkeypatch.setenv(vlm.ENV_TIMEOUT_S, "7.5")
    client = vlm.VlmClient("m", "http://127.0.0.1:9/v1", "sk-test", exemplars=())
    assert client.total_timeout_s == 7.5
    assert vlm.VlmClient(
        "m", "http://127.0.0.1:9/v1", "sk-test", exemplars=(), total_timeout_s=3.0
    ).total_timeout_s == 3.0  # the argument wins over the variable
    monkeypatch.setenv(vlm.ENV_TIMEOUT_S, "soon")
    with pytest.raises(ValueError, match=vlm.ENV_TIMEOUT_S):
        vlm.VlmClient("m", "http://127.0.0.1:9/v1", "sk-test", exemplars=())


def test_hanging_server_is_cut_off_at_the_configured_deadline(image, monkeypatch):
    monkeypatch.setenv(vlm.ENV_TIMEOUT_S, "0.8")
    with ChatServer([Reply(GOOD, delay_s=30.0)]) as server:  # hangs on 127.0.0.1
        client = _hanging_client(server, backoff_s=0.01)
        start = time.monotonic()
        with pytest.raises(vlm.VlmTimeoutError) as info:
            client.propose(image, "pick up the cup")
        elapsed = time.monotonic() - start
    assert elapsed < 5.0  # 0.8 s, plus slack for a loaded machine
    msg = str(info.value)
    assert "within 0.8 s" in msg and "total_timeout_s" in msg and vlm.ENV_TIMEOUT_S in msg


@pytest.mark.slow
def test_hanging_server_with_the_default_deadline(image, monkeypatch):
    monkeypatch.delenv(vlm.ENV_TIMEOUT_S, raising=False)
    with ChatServer([Reply(GOOD, delay_s=60.0)]) as server:
        client = _hanging_client(server)
        start = time.monotonic()
        with pytest.raises(vlm.VlmTimeoutError, match=vlm.ENV_TIMEOUT_S):
            client.propose(image, "pick up the cup")
        elapsed = time.monotonic() - start
    assert elapsed <= 30.0 + 2.0  # well before the old 120 s
    assert len(server.requests) >= 1


@pytest.mark.slow
def test_command_line_errors_are_one_line(tmp_path):
    import os
    import pathlib
    import subprocess
    import sys

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    repo = pathlib.Path(__file__).resolve().parents[2]
    image = vlm.DEFAULT_EXEMPLAR_DIR / "bridge_ep00.jpg"
    args = [sys.executable, str(repo / "experiments" / "query_vlm.py"), "--image", str(image)]
    args += ["--instruction", "put cup in sink", "--model", "m", "--timeout_s", "2"]
    args += ["--base_url", f"http://127.0.0.1:{port}/v1"]
    env = {**os.environ, "PYTHONPATH": str(repo)}
    plain = subprocess.run(args, env=env, capture_output=True, text=True, timeout=180)
    assert plain.returncode == 1 and plain.stdout == ""
    lines = plain.stderr.strip().splitlines()
    assert len(lines) == 1 and "VlmUnreachableError" in lines[0] and f":{port}" in lines[0]
    assert "--traceback" in lines[0]
    full = subprocess.run(
        [*args, "--traceback"], env=env, capture_output=True, text=True, timeout=180
    )
    assert full.returncode == 1 and "Traceback (most recent call last)" in full.stderr

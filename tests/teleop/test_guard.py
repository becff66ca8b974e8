"""The teleop server's guard: its own Host and Origin, and the run's token, or a reason to refuse."""

from __future__ import annotations

from trail.teleop.guard import Guard, new_token

TOKEN = "test-token-0123456789abcdef"


def test_the_servers_own_host_origin_and_token_pass():
    guard = Guard(8765, TOKEN)
    for host in ("127.0.0.1:8765", "localhost:8765"):
        assert guard.refusal(host, f"http://{host}", TOKEN, None) is None
        assert guard.refusal(host, None, None, TOKEN) is None  # a client that sends no Origin, the cookie's token


def test_another_host_or_origin_is_refused_even_with_the_token():
    guard = Guard(8765, TOKEN)
    for host in ("evil.example.com:8765", "127.0.0.1:8766", "127.0.0.1", None):
        assert "Host" in guard.refusal(host, None, TOKEN, TOKEN), host  # DNS rebinding names another host
    for origin in ("http://evil.example.com", "http://127.0.0.1:8766", "https://127.0.0.1:8765", "null", ""):
        assert "Origin" in guard.refusal("127.0.0.1:8765", origin, TOKEN, TOKEN), origin


def test_a_missing_or_wrong_token_is_refused_and_no_token_mode_checks_only_host_and_origin():
    guard = Guard(8765, TOKEN)
    for query, cookie in ((None, None), ("wrong", None), (None, "wrong"), (TOKEN[:-1], None), ("", "")):
        assert "token" in guard.refusal("127.0.0.1:8765", None, query, cookie), (query, cookie)
    open_guard = Guard(8765, None)
    assert open_guard.refusal("127.0.0.1:8765", None, None, None) is None
    assert open_guard.refusal("127.0.0.1:8765", "http://evil.example.com", None, None) is not None


def test_tokens_are_new_each_run_and_url_safe():
    tokens = {new_token() for _ in range(100)}
    assert len(tokens) == 100 and all(len(t) == 32 and t.replace("-", "").replace("_", "").isalnum() for t in tokens)

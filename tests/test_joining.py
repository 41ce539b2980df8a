import time

from silog.replay.joining import joining_token, wait_joiners
from silog.replay.zenoh_config import ZenohSettings, free_loopback_port, open_session


def test_a_replay_waits_while_a_recorder_joins_and_no_longer() -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with (
        open_session(ZenohSettings(listen=[endpoint])) as replay,
        open_session(ZenohSettings(connect=[endpoint])) as recorder,
    ):
        token = joining_token(recorder)
        deadline = time.monotonic() + 10
        while not list(replay.liveliness().get("silog/@joining/*", timeout=1)):
            assert time.monotonic() < deadline, "the token never reached the replay"
            time.sleep(0.02)
        assert not wait_joiners(replay, timeout_s=0.2)
        token.undeclare()
        started = time.monotonic()
        assert wait_joiners(replay, timeout_s=5.0)
        assert time.monotonic() - started < 2.0

"""--foxglove: a Foxglove WebSocket client receives the recording's channels live, the same
topics, schemas and CDR bytes as the MCAP file. Skipped without the foxglove extra."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("foxglove")

from ws_client import FoxgloveClient  # noqa: E402

from tactcal.recording.channels import CHANNELS, TOPIC_META  # noqa: E402
from tactcal.recording.live_view import FoxgloveView, parse_address  # noqa: E402


def test_a_client_gets_the_recordings_channels_and_bytes(tmp_path) -> None:
    from mcap.reader import make_reader

    from tactcal.recording import McapRecorder

    view = FoxgloveView("127.0.0.1", 0)
    try:
        rec = McapRecorder(tmp_path / "run.mcap", live=view, fsync=False)
        client = FoxgloveClient("127.0.0.1", view.port)
        info = client.next_json("serverInfo")
        assert info["name"] == "tactcal"
        channels = {c["topic"]: c for c in client.next_json("advertise")["channels"]}
        assert set(channels) == {topic for topic, _, _ in CHANNELS}
        meta = channels[TOPIC_META]
        assert meta["encoding"] == "cdr" and meta["schemaEncoding"] == "ros2msg"
        assert meta["schemaName"] == "tactcal_msgs/msg/Metadata"
        received = []
        for k in range(20):  # until one arrives: a subscription can race the advertisement
            client.send_json({"op": "subscribe",
                              "subscriptions": [{"id": 7 + k, "channelId": meta["id"]}]})
            rec.metadata({"probe": k})
            client.sock.settimeout(1.0)
            try:
                received.append(client.next_message())
                break
            except TimeoutError:
                continue
        assert received, "no message arrived"
        sub, log_ns, payload = received[0]
        rec.event(0.0, "phase_start", "ep1")  # a run's data: the file takes its name
        rec.close()
        client.close()
    finally:
        view.close()
    with open(tmp_path / "run.mcap", "rb") as fh:
        recorded = {(m.log_time, bytes(m.data)) for _, ch, m in make_reader(fh).iter_messages()
                    if ch.topic == TOPIC_META}
    assert sub >= 7 and (log_ns, payload) in recorded  # the file's own message, byte for byte
    schema = next(m for topic, m, _ in CHANNELS if topic == TOPIC_META).schema()
    assert meta["schema"] == schema  # ros2msg text, as written into the file


def test_a_simulated_calibration_streams(monkeypatch, capsys, tmp_path) -> None:
    """The whole run: a client that connects while it goes receives /joint_states."""
    from conftest import run_cli

    import tactcal.recording.live_view as lv

    ports: list[int] = []
    opened = threading.Event()
    real_init = lv.FoxgloveView.__init__

    def init(self, *a, **k):
        real_init(self, *a, **k)
        ports.append(self.port)
        opened.set()

    monkeypatch.setattr(lv.FoxgloveView, "__init__", init)
    got: list[tuple[int, int, bytes]] = []

    def watch() -> None:
        if not opened.wait(300):
            return
        client = FoxgloveClient("127.0.0.1", ports[0])
        client.next_json("serverInfo")
        chans: dict[str, int] = {}
        while "/joint_states" not in chans:  # advertised when the recording opens
            chans.update({c["topic"]: c["id"] for c in client.next_json("advertise")["channels"]})
        # a subscription can race the server's own note of a channel it just advertised (it
        # then answers "unknown channel"): asked again, with a new id, until messages come
        client.sock.settimeout(2.0)
        try:
            for sub in range(1, 20):
                client.send_json({"op": "subscribe", "subscriptions": [
                    {"id": sub, "channelId": chans["/joint_states"]}]})
                try:
                    while len(got) < 5:
                        got.append(client.next_message())
                    break
                except TimeoutError:
                    continue
        except (ConnectionError, OSError):
            pass
        client.close()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    code, out, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--seed", "1",
                             "--foxglove", "--foxglove-address", "127.0.0.1:0",
                             "-o", str(tmp_path / "t.yaml"), "--record", str(tmp_path / "r.mcap"))
    watcher.join(30)
    assert code == 0, err
    assert f"live view: ws://127.0.0.1:{ports[0]}" in err
    assert got and all(payload for _, _, payload in got)


@pytest.mark.parametrize("text,ok", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:0", ("0.0.0.0", 0)),
                                     ("[::1]:9000", ("::1", 9000)), ("x", None), ("1:70000", None)])
def test_the_address(text, ok) -> None:
    from tactcal.errors import InputError

    if ok is None:
        with pytest.raises(InputError, match="--foxglove-address"):
            parse_address(text)
    else:
        assert parse_address(text) == ok


def test_a_replay_refuses_it(monkeypatch, capsys, tmp_path) -> None:
    from conftest import run_cli

    code, _, err = run_cli(monkeypatch, capsys, "calibrate", "--replay", str(tmp_path / "x.mcap"),
                           "--foxglove")
    assert code == 2 and "--foxglove" in err

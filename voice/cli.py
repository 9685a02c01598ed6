"""``fts-client say`` and ``fts-client listen`` (docs/voice.md): a sentence of the command language run by a
station's command line, typed or spoken.

Both send the station's own ``say`` verb (on ``fts/station/<id>/cmd/say``), so a script has every panel function
the command line has (a camera to a monitor, ACK, a procedure's review) and the same confirmation: a motion is
echoed and waits for "execute" (``--execute`` answers it). Each reply is printed as it comes (and spoken with
espeak-ng where installed: ``say --speak``, ``listen`` unless ``--quiet``).

- ``say TEXT...``: exit 0 when it ran (or waits for execute), 1 when it was refused, failed or cancelled, 2 for a
  usage error, 3 when nothing answers.
- ``listen [--wav FILE ...]``: recognises speech offline with pocketsphinx restricted to the language
  (:mod:`voice.speech`): each WAV file given, or push-to-talk from the microphone (Enter to talk, Enter to stop).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.protocol import codec
from server.protocol.cli import Runner, Subcommand
from server.protocol.messages import SAY_MAX_CHARS

if TYPE_CHECKING:
    from server.protocol.client import Client

DEFAULT_STATION = "afd"
POLL_S = 0.1
"""How often a run is asked about while it goes on."""


def _target(args: argparse.Namespace) -> str:
    return args.to or args.station or DEFAULT_STATION


def _configure_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--to", default=None, help="the station whose command line runs it (default --station, else afd)")
    p.add_argument("--execute", action="store_true", help="answer a motion's echo with 'execute' (scripts)")
    p.add_argument("--max-seconds", type=float, default=90.0, help="give up following a run after this long")


def _configure_say(p: argparse.ArgumentParser) -> None:
    p.add_argument("text", nargs="+", help="the sentence, e.g. camera two left wrist")
    p.add_argument("--speak", action="store_true", help="speak the replies with espeak-ng where installed")
    _configure_common(p)


def _start_say(args: argparse.Namespace) -> int | Runner:
    text = " ".join(args.text).strip()
    if not text or len(text) > SAY_MAX_CHARS:
        print(f"fts-client say: the sentence must be 1..{SAY_MAX_CHARS} characters", file=sys.stderr)
        return 2
    if not 0 < args.max_seconds <= 3600:
        print("fts-client say: --max-seconds must be within (0, 3600]", file=sys.stderr)
        return 2
    speak = _speaker(args.speak)
    return lambda client: say(client, _target(args), text, execute=args.execute, max_seconds=args.max_seconds,
                              speak=speak)


def _speaker(on: bool) -> Callable[[str], None]:
    if not on:
        return lambda text: None
    from voice.speech import say_aloud

    def speak(text: str) -> None:
        say_aloud(text)

    return speak


def say(client: Client, station: str, text: str, *, execute: bool = False, max_seconds: float = 90.0,
        speak: Callable[[str], None] = lambda text: None, out: Callable[[str], None] = print) -> int:
    """Runs ``text`` at ``station``, prints (and speaks) each reply, follows the run to its end; the exit code."""
    timeout = max(client.timeout, 5.0)
    reply = client.request("say", codec.dumps({"text": text}), timeout, sender=station)
    if not reply.ok:
        out(f"{reply.error}")
        speak("command refused")
        return 1
    status = _follow(client, station, reply.data, timeout, max_seconds, speak, out)
    if status.get("state") == "echo" and execute:
        reply = client.request("say", codec.dumps({"text": "execute"}), timeout, sender=station)
        if not reply.ok:
            out(f"{reply.error}")
            return 1
        status = _follow(client, station, reply.data, timeout, max_seconds, speak, out)
    return 0 if status.get("state") in ("done", "echo", "running") else 1


def _follow(client: Client, station: str, status: dict[str, Any], timeout: float, max_seconds: float,
            speak: Callable[[str], None], out: Callable[[str], None]) -> dict[str, Any]:
    shown = 0
    deadline = time.monotonic() + max_seconds
    while True:
        replies, spoken = status.get("replies", []), status.get("spoken", [])
        for i in range(shown, len(replies)):
            out(replies[i])
            if i < len(spoken):
                speak(spoken[i])
        shown = len(replies)
        if status.get("finished") or time.monotonic() >= deadline:
            return status
        time.sleep(POLL_S)
        reply = client.request("say", codec.dumps({"run": status["run"]}), timeout, sender=station)
        if not reply.ok:
            out(f"{reply.error}")
            return {"state": "failed"}
        status = reply.data


def _configure_listen(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wav", nargs="+", type=Path, default=None,
                   help="recognise these WAV files (16-bit PCM, any rate) instead of the microphone")
    p.add_argument("--quiet", action="store_true", help="do not speak the replies")
    _configure_common(p)


def _start_listen(args: argparse.Namespace) -> int | Runner:
    from voice.speech import SpeechUnavailable, microphone

    if args.wav:
        missing = [str(p) for p in args.wav if not p.is_file()]
        if missing:
            print(f"fts-client listen: no such file: {', '.join(missing)}", file=sys.stderr)
            return 2
        record = None
    else:
        try:
            record = microphone()
        except SpeechUnavailable as exc:
            print(f"fts-client listen: {exc}", file=sys.stderr)
            return 2
    speak = _speaker(not args.quiet)
    return lambda client: listen(client, _target(args), args.wav, record, execute=args.execute,
                                 max_seconds=args.max_seconds, speak=speak)


def listen(client: Client, station: str, wavs: list[Path] | None, record: Callable[..., bytes] | None, *,
           execute: bool = False, max_seconds: float = 90.0, speak: Callable[[str], None] = lambda text: None,
           out: Callable[[str], None] = print) -> int:
    """Recognises each utterance (the files, or push-to-talk) and says it at ``station``; the exit code (1 if any
    was not recognised or did not run)."""
    from voice.language import Language
    from voice.speech import Recogniser, SpeechUnavailable, read_wav
    from voice.vocabulary import Vocabulary

    try:
        recogniser = Recogniser(Language(Vocabulary.of(client.info())))
    except SpeechUnavailable as exc:
        out(f"fts-client listen: {exc}")
        return 2
    worst = 0
    try:
        for pcm in _utterances(wavs, record, read_wav, out):
            heard = recogniser.decode(pcm)
            if not heard:
                out("heard nothing the command language has")
                speak("say again")
                worst = 1
                continue
            out(f"heard: {heard}")
            worst = max(worst, say(client, station, heard, execute=execute, max_seconds=max_seconds, speak=speak,
                                   out=out))
    finally:
        recogniser.close()
    return worst


def _utterances(wavs: list[Path] | None, record: Callable[..., bytes] | None, read_wav: Callable[[Path], bytes],
                out: Callable[[str], None]) -> Any:
    if wavs:
        for path in wavs:
            yield read_wav(path)
        return
    assert record is not None
    while True:
        out("push to talk: press Enter, speak, press Enter again (Ctrl-D to stop)")
        if not sys.stdin.readline():
            return
        yield record(sys.stdin.readline)


SAY = Subcommand("say", "run a sentence of the command language on a station's command line (docs/voice.md): "
                 "camera two left wrist, freeze left, flex right elbow 10 degrees then execute",
                 _configure_say, _start_say)
LISTEN = Subcommand("listen", "recognise spoken commands offline (pocketsphinx; push-to-talk or --wav files) and run "
                    "them on a station's command line (docs/voice.md)", _configure_listen, _start_listen)

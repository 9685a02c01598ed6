"""Offline speech (issue 21 item 4): pocketsphinx, with the US English model its wheel ships, restricted to the
command language's JSGF grammar (:mod:`voice.jsgf`); push-to-talk capture from a microphone where one can be read;
``espeak-ng`` for spoken replies where it is installed.

pocketsphinx wants 16 kHz, 16-bit mono PCM. A WAV at another rate (espeak-ng writes 22 050 Hz) is resampled with a
polyphase low-pass filter (``scipy.signal.resample_poly``): linear interpolation aliases enough to lose most words.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import wave
from collections.abc import Callable
from pathlib import Path

from voice import jsgf
from voice.language import Language

RATE = 16000
"""The recogniser's sample rate (Hz)."""
BLOCK = 2048
"""Bytes of PCM handed to the decoder at a time (64 ms)."""
PAD_S = 0.3
"""Silence put before and after a recording that starts or ends on speech (a synthesised one does): the decoder
needs a little silence to settle its noise and cepstral estimates."""
SEARCH = {"beam": 1e-35, "wbeam": 1e-25, "maxhmmpf": 2000}
"""Narrower than pocketsphinx's defaults (1e-48, 7e-29, 30000 HMMs a frame): on the test's dozen commands the same
10 of 12 recognised in half the time (docs/voice.md)."""
NOISE_FLOOR = 80.0
"""The standard deviation (16-bit steps, about -52 dBFS) of the noise added to every utterance before decoding,
from a fixed seed. A microphone always has a noise floor; synthesised speech has exact digital silence between its
words, which leaves the decoder's live cepstral mean and its silence model estimating from nothing. Measured on 29
commands in three espeak-ng voices at two speeds, in shuffled orders (docs/voice.md): 52 % right without it, 82 %
at 30, 86 % at 80; the test's dozen in the en-us voice 23 or 24 of 24 in every order tried."""
MAX_SECONDS = 15.0
"""The longest push-to-talk utterance recorded (s)."""


class SpeechUnavailable(RuntimeError):
    """No recogniser, no microphone or no speech synthesiser here; the message says what is missing."""


def dictionary_path() -> str:
    import pocketsphinx

    return os.path.join(pocketsphinx.get_model_path(), "en-us", "cmudict-en-us.dict")


class Recogniser:
    """pocketsphinx restricted to ``language``'s sentences.

    Args:
        language: The command language with the robot side's vocabulary.
        folder: Where the grammar and dictionary files go (a temporary folder if None).
    """

    def __init__(self, language: Language, folder: Path | None = None) -> None:
        try:
            from pocketsphinx import Decoder
        except ImportError as exc:  # pinned in pyproject; a trimmed install may lack it
            raise SpeechUnavailable(f"pocketsphinx is not installed ({exc})") from exc
        self._tmp = None if folder is not None else tempfile.TemporaryDirectory(prefix="fts-voice-")
        where = folder if folder is not None else Path(self._tmp.name)  # type: ignore[union-attr]
        self.grammar, self.dictionary = jsgf.write(language, where, jsgf.cmudict(dictionary_path()))
        self.decoder = Decoder(samprate=RATE, jsgf=str(self.grammar), dict=str(self.dictionary), loglevel="FATAL",
                               **SEARCH)
        self._primed = False

    def decode(self, pcm: bytes) -> str:
        """The sentence heard in 16 kHz 16-bit mono PCM, or "" for none."""
        pcm = with_noise_floor(pcm)
        if not self._primed:
            # The live cepstral mean starts from the model's default, not this channel's, and the first utterance
            # decoded from it lost words ("camera two bay aft port" came back empty); one pass first moves it here.
            self._decode(pcm)
            self._primed = True
        return self._decode(pcm)

    def _decode(self, pcm: bytes) -> str:
        d = self.decoder
        d.start_utt()
        # In blocks, as from a microphone: the whole utterance at once (full_utt) normalises the cepstra over it,
        # and measured worse on the synthesised commands (a third of them lost a word).
        for i in range(0, len(pcm), BLOCK):
            d.process_raw(pcm[i:i + BLOCK], False, False)
        d.end_utt()
        hyp = d.hyp()
        return hyp.hypstr.strip() if hyp is not None else ""

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()


def with_noise_floor(pcm: bytes, sigma: float = NOISE_FLOOR, seed: int = 0) -> bytes:
    """``pcm`` (16-bit mono) with Gaussian noise of ``sigma`` added (:data:`NOISE_FLOOR`); the same noise for the
    same input, so a recording is recognised the same way every time."""
    import numpy as np

    samples = np.frombuffer(pcm, dtype="<i2").astype(np.float64)
    samples += np.random.default_rng(seed).normal(0.0, sigma, samples.size)
    return np.clip(np.rint(samples), -32768, 32767).astype("<i2").tobytes()


def read_wav(path: Path) -> bytes:
    """A WAV file as 16 kHz 16-bit mono PCM (first channel; resampled with a low-pass filter if needed).

    Raises:
        ValueError: For a file that is not 16-bit PCM WAV.
    """
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2:
            raise ValueError(f"{path}: {8 * w.getsampwidth()}-bit samples; 16-bit PCM WAV only")
        rate, channels, frames = w.getframerate(), w.getnchannels(), w.readframes(w.getnframes())
    return to_16k(frames, rate, channels)


def to_16k(frames: bytes, rate: int, channels: int = 1) -> bytes:
    import numpy as np

    samples = np.frombuffer(frames, dtype="<i2").reshape(-1, channels)[:, 0].astype(np.float64)
    if rate != RATE:
        from scipy.signal import resample_poly

        g = math.gcd(RATE, rate)
        samples = resample_poly(samples, RATE // g, rate // g)
    pad = np.zeros(int(RATE * PAD_S))
    return np.clip(np.concatenate([pad, samples, pad]), -32768, 32767).astype("<i2").tobytes()


def espeak() -> str | None:
    """The ``espeak-ng`` program, if installed."""
    return shutil.which("espeak-ng")


def synthesize(text: str, path: Path, speed_wpm: int = 130, voice: str = "en-us") -> Path:
    """Writes ``text`` spoken by espeak-ng to the WAV ``path``.

    Raises:
        SpeechUnavailable: Without espeak-ng.
    """
    program = espeak()
    if program is None:
        raise SpeechUnavailable("espeak-ng is not installed (Debian: apt-get install espeak-ng)")
    subprocess.run([program, "-v", voice, "-s", str(speed_wpm), "-w", str(path), text], check=True, capture_output=True,
                   timeout=30)
    return path


def say_aloud(text: str) -> bool:
    """Speaks ``text`` with espeak-ng where it is installed (and there is a sound device); False if it is not."""
    program = espeak()
    if program is None:
        return False
    try:
        subprocess.run([program, text], check=False, capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return True


def microphone() -> Callable[[Callable[[], None]], bytes]:
    """A push-to-talk recorder: called with a function that returns when the operator lets go (Enter), it records
    from the default capture device until then and returns 16 kHz PCM. Through ALSA's ``arecord``, else the
    ``sounddevice`` module.

    Raises:
        SpeechUnavailable: Neither is there, or no capture device is.
    """
    program = shutil.which("arecord")
    if program is not None:
        def record_arecord(wait: Callable[[], None]) -> bytes:
            proc = subprocess.Popen([program, "-q", "-f", "S16_LE", "-r", str(RATE), "-c", "1", "-t", "raw",
                                     "-d", str(int(MAX_SECONDS))], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            wait()
            proc.terminate()
            out, err = proc.communicate(timeout=5)
            if not out and err:
                raise SpeechUnavailable(f"arecord: {err.decode(errors='replace').strip()}")
            return out

        return record_arecord
    try:
        import sounddevice  # type: ignore[import-not-found]
    except (ImportError, OSError) as exc:  # OSError: the module is there, PortAudio is not
        raise SpeechUnavailable(f"no microphone capture here: no ALSA arecord, and no sounddevice module ({exc}); "
                                "give recorded speech with --wav FILE") from None
    try:
        sounddevice.query_devices(kind="input")
    except Exception as exc:  # PortAudio's own error types
        raise SpeechUnavailable(f"no capture device: {exc}") from exc

    def record_sd(wait: Callable[[], None]) -> bytes:
        chunks: list[bytes] = []
        with sounddevice.RawInputStream(samplerate=RATE, channels=1, dtype="int16",
                                        callback=lambda data, *_: chunks.append(bytes(data))):
            wait()
        return b"".join(chunks)

    return record_sd

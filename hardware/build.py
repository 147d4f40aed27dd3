"""Build the LED firmware (Arduino core + sketch, by hand with avr-g++) and the simavr harness.

No arduino-builder: the Debian ``arduino-core-avr`` sources are compiled with the flags of its ``platform.txt``
for an Uno (ATmega328P, 16 MHz, variant ``standard``), minus LTO. Objects are cached in the build folder under a
hash of the flags, so a second build only relinks what changed. Debian's core needs ``-DDECIMAL_DIG=17`` for
``WString.cpp`` with avr-gcc 5.4.

    python -m gridswarm.hardware.build [--out DIR]     # prints the .elf, .hex and harness paths
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from gridswarm.errors import GridswarmError

HERE = Path(__file__).resolve().parent
SKETCH = HERE / "firmware" / "tcl_leds"
SIM = HERE / "sim"
ARDUINO = Path(os.environ.get("ARDUINO_AVR", "/usr/share/arduino/hardware/arduino/avr"))
MCU = "atmega328p"
F_CPU = 16_000_000
DEFINES = [f"-DF_CPU={F_CPU}L", "-DARDUINO=10807", "-DARDUINO_AVR_UNO", "-DARDUINO_ARCH_AVR", "-DDECIMAL_DIG=17"]
COMMON = ["-c", "-g", "-Os", "-Wall", "-ffunction-sections", "-fdata-sections", f"-mmcu={MCU}", *DEFINES]
CFLAGS = [*COMMON, "-std=gnu11"]
CXXFLAGS = [*COMMON, "-std=gnu++11", "-fpermissive", "-fno-exceptions", "-fno-threadsafe-statics"]
SFLAGS = ["-c", "-g", "-x", "assembler-with-cpp", f"-mmcu={MCU}", *DEFINES]
APT_PACKAGES = ("gcc-avr", "avr-libc", "arduino-core-avr", "simavr", "libsimavr-dev")


class BuildError(GridswarmError):
    def __init__(self, what: str, output: str = "") -> None:
        tail = "\n".join(output.strip().splitlines()[-30:])
        super().__init__(f"hardware build: {what}" + (f"\n{tail}" if tail else ""))


@dataclass(frozen=True)
class Artifacts:
    elf: Path  # firmware, loadable by simavr and avrdude
    hex: Path  # firmware as Intel HEX, for avrdude
    harness: Path  # the simavr harness program


def default_out() -> Path:
    """``hardware/build`` of a source tree (gitignored), else a per-user cache (installed wheel)."""
    if "GRIDSWARM_HW_BUILD" in os.environ:
        return Path(os.environ["GRIDSWARM_HW_BUILD"])
    return HERE / "build" if os.access(HERE, os.W_OK) else Path.home() / ".cache" / "gridswarm" / "hardware"


def missing_tools() -> list[str]:
    """Tools or files a build needs that this machine lacks (empty: it can build)."""
    need = [t for t in ("avr-gcc", "avr-g++", "avr-objcopy", "cc", "make") if shutil.which(t) is None]
    if not (ARDUINO / "cores" / "arduino" / "Arduino.h").exists():
        need.append(f"{ARDUINO} (arduino-core-avr)")
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        need.append("/usr/include/simavr (libsimavr-dev)")
    return need


def _run(cmd: list[str], cwd: Path | None = None) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{Path(cmd[0]).name} failed on {cmd[-1]}", proc.stdout + proc.stderr)


def _stale(target: Path, sources: list[Path]) -> bool:
    return not target.exists() or any(s.stat().st_mtime > target.stat().st_mtime for s in sources)


def _compile(src: Path, obj: Path, includes: list[str], headers: list[Path]) -> Path:
    if _stale(obj, [src, *headers]):
        obj.parent.mkdir(parents=True, exist_ok=True)
        if src.suffix == ".c":
            cmd = ["avr-gcc", *CFLAGS]
        elif src.suffix == ".S":
            cmd = ["avr-gcc", *SFLAGS]
        else:
            cmd = ["avr-g++", *CXXFLAGS]
        _run([*cmd, *includes, "-o", str(obj), str(src)])
    return obj


def _sketch_cpp(out: Path) -> Path:
    """The .ino as the translation unit arduino-builder would make of it (the sketch declares before use)."""
    ino = SKETCH / "tcl_leds.ino"
    cpp = out / "tcl_leds.ino.cpp"
    text = f'#include <Arduino.h>\n#line 1 "{ino}"\n{ino.read_text()}'
    if not cpp.exists() or cpp.read_text() != text:
        cpp.write_text(text)
    return cpp


def build_firmware(out: Path) -> tuple[Path, Path]:
    """Compile core and sketch, link; returns (elf, hex)."""
    core_dir = ARDUINO / "cores" / "arduino"
    includes = [f"-I{core_dir}", f"-I{ARDUINO / 'variants' / 'standard'}", f"-I{SKETCH}"]
    flags_hash = hashlib.sha256(repr((CFLAGS, CXXFLAGS, SFLAGS, includes)).encode()).hexdigest()[:10]
    objdir = out / f"obj-{flags_hash}"
    objdir.mkdir(parents=True, exist_ok=True)
    core_headers = sorted(core_dir.glob("*.h"))
    sources = sorted(p for p in core_dir.iterdir() if p.suffix in (".c", ".cpp", ".S"))
    sketch_headers = sorted(SKETCH.glob("*.h"))
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        jobs = [pool.submit(_compile, s, objdir / "core" / f"{s.name}.o", includes, core_headers) for s in sources]
        sketch = pool.submit(_compile, _sketch_cpp(objdir), objdir / "tcl_leds.ino.o", includes,
                             [*core_headers, *sketch_headers])
        core_objs, sketch_obj = [j.result() for j in jobs], sketch.result()
    elf, hex_ = out / "tcl_leds.elf", out / "tcl_leds.hex"
    if _stale(elf, [sketch_obj, *core_objs]):
        _run(["avr-gcc", "-Os", "-Wl,--gc-sections", f"-mmcu={MCU}", "-o", str(elf),
              str(sketch_obj), *map(str, core_objs), "-lm"])
    if _stale(hex_, [elf]):
        _run(["avr-objcopy", "-O", "ihex", "-R", ".eeprom", str(elf), str(hex_)])
    return elf, hex_


def build_harness(out: Path) -> Path:
    """The simavr harness, through ``hardware/sim/Makefile``."""
    _run(["make", "--no-print-directory", "-C", str(SIM), f"OUT={out}"])
    return out / "tcl_leds_sim"


def build(out: Path | None = None) -> Artifacts:
    """Firmware and harness, rebuilt only where sources changed. Concurrent builds (two test runs) take turns."""
    if need := missing_tools():
        raise BuildError(f"missing {', '.join(need)}; apt-get install {' '.join(APT_PACKAGES)}")
    out = (out or default_out()).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        elf, hex_ = build_firmware(out)
        return Artifacts(elf=elf, hex=hex_, harness=build_harness(out))


def firmware_size(elf: Path) -> dict[str, int]:
    """Flash (text + data) and static RAM (data + bss) in bytes, from avr-size."""
    lines = subprocess.run(["avr-size", str(elf)], capture_output=True, text=True, check=True).stdout.splitlines()
    text, data, bss = (int(v) for v in lines[1].split()[:3])
    return {"flash": text + data, "ram": data + bss}


if __name__ == "__main__":
    target = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else None
    art = build(target)
    print(f"elf {art.elf}\nhex {art.hex}\nharness {art.harness}\nsize {firmware_size(art.elf)}")

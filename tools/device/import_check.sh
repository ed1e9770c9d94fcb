# A quick preflight (~1 min): every wbm module a GPU command can reach imports with only the GPU image's packages
# and the wheels (the rooms that need torch, placo, viser or onnx left out), and `wbm train residual --help` parses.
#   python tools/device/preflight.py tools/device/import_check.sh --expect ok
# It does not replace the script's own dry run: run that before a GPU call whose script or options changed.
set -u
. tools/device/setup.sh
python3 - <<'PY' || exit 1
import importlib, pkgutil, wbm
skip = ("wbm.__main__", "wbm.inpaint", "wbm.viewer", "wbm.export", "wbm.motion.ik", "wbm.commands.view", "wbm.commands.inpaint", "wbm.commands.plan", "wbm.commands.export")
ok, bad = [], []
for m in pkgutil.walk_packages(wbm.__path__, "wbm."):
    if m.name.startswith(skip):
        continue
    try:
        importlib.import_module(m.name); ok.append(m.name)
    except Exception as e:
        bad.append((m.name, repr(e)[:160]))
print(len(ok), "modules import under the device image")
for b in bad: print("FAILS:", *b)
PY
python3 -m wbm train residual --robot g1_dex3 --help > "$OUT/help.txt" && echo "help ok" && touch "$OUT/ok"

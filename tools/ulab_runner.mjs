#!/usr/bin/env node
// Run portable tests under the MicroPython WebAssembly build that includes ulab.
//
//   node tools/ulab_runner.mjs [--root REPO] [-k SUBSTR] [--mem] [--heapsize BYTES]
//                              FILE_OR_DIR...
//   node tools/ulab_runner.mjs [--root REPO] [--plain] [--mpy DIR] --exec FILE.py
//
// --exec runs one script instead of the tests (sys.path: shared_model, device, tools),
// e.g. the heap probes of tools/bench_board_mem.py; --plain uses micropython.wasm (no ulab).
//
// Copies shared_model/, device/, host/dipcal/simboard/sensor/, tests/mp/, tests/ulab/ (*.py), tools/mp_runner.py
// and the requested test files into the wasm MEMFS under /repo, then runs
// mp_runner.main() there.  Output is mp_runner's; exit code 1 on any failure.
// Needs: npm ci in tools/node (see tools/dev.py).

import { createRequire } from "node:module";
import { fileURLToPath, pathToFileURL } from "node:url";
import fs from "node:fs";
import path from "node:path";

const here = path.dirname(fileURLToPath(import.meta.url));
const PKG = "@micropython/micropython-webassembly-pyscript";
const nodeDir = path.join(here, "node");

function die(msg, code = 2) {
  process.stderr.write(`ulab_runner: ${msg}\n`);
  process.exit(code);
}

// ---- arguments ---------------------------------------------------------
let root = path.resolve(here, "..");
let heapsize = 2 * 1024 * 1024;
let execFile = null;
let plain = false;
let mpyDir = null;
const runnerArgs = [];
const targets = [];
const argv = process.argv.slice(2);
for (let i = 0; i < argv.length; i++) {
  const a = argv[i];
  if (a === "--root") root = path.resolve(argv[++i]);
  else if (a === "--heapsize") heapsize = parseInt(argv[++i], 10);
  else if (a === "-k") runnerArgs.push("-k", argv[++i]);
  else if (a === "--mem") runnerArgs.push("--mem");
  else if (a === "--exec") execFile = path.resolve(argv[++i]);
  else if (a === "--plain") plain = true;
  else if (a === "--mpy") mpyDir = path.resolve(argv[++i]);
  else if (a === "-h" || a === "--help") {
    console.log("usage: node tools/ulab_runner.mjs [--root REPO] [-k SUBSTR] [--mem] [--heapsize N] FILE_OR_DIR...\n" +
                "       node tools/ulab_runner.mjs [--root REPO] [--plain] [--heapsize N] --exec FILE.py\n" +
                "  --exec FILE.py  run one script (sys.path: /repo/shared_model, /repo/device, /repo/tools)\n" +
                "  --plain         micropython.wasm (no ulab) instead of micropython-ulab.wasm\n" +
                "  --mpy DIR       copy DIR (e.g. mpy-cross output) to /repo/mpy, first on sys.path");
    process.exit(0);
  } else targets.push(path.resolve(a));
}
if (targets.length === 0 && execFile === null) targets.push(path.join(root, "tests/ulab"), path.join(root, "tests/mp"));

// ---- load the wasm build ------------------------------------------------
const pkgDir = path.join(nodeDir, "node_modules", PKG);
const wasmPath = path.join(pkgDir, plain ? "micropython.wasm" : "micropython-ulab.wasm");
if (!fs.existsSync(wasmPath)) die(`${wasmPath} not found; run: (cd tools/node && npm ci)`);
const require = createRequire(path.join(nodeDir, "package.json"));
let entry;
try {
  entry = require.resolve(PKG);
} catch {
  entry = path.join(pkgDir, "micropython.mjs");
}
const { loadMicroPython } = await import(pathToFileURL(entry).href);

const out = (line) => process.stdout.write(line + "\n");
const err = (line) => process.stderr.write(line + "\n");
const mp = await loadMicroPython({ url: wasmPath, stdout: out, stderr: err, heapsize });
const FS = mp.FS;
if (!FS || typeof FS.writeFile !== "function") die("wasm module does not expose FS");

// ---- copy sources into /repo -------------------------------------------
const VROOT = "/repo";
function mkdirp(vdir) {
  let cur = "";
  for (const part of vdir.split("/").filter(Boolean)) {
    cur += "/" + part;
    try { FS.mkdir(cur); } catch { /* exists */ }
  }
}
function toVirtual(hostPath) {
  const rel = path.relative(root, hostPath);
  if (rel.startsWith("..") || path.isAbsolute(rel)) {
    return path.posix.join(VROOT, "_extra", path.basename(hostPath));
  }
  return path.posix.join(VROOT, ...rel.split(path.sep));
}
function copyTree(hostPath) {
  if (!fs.existsSync(hostPath)) return;
  const st = fs.statSync(hostPath);
  if (st.isDirectory()) {
    if (path.basename(hostPath) === "__pycache__") return;
    mkdirp(toVirtual(hostPath));
    for (const name of fs.readdirSync(hostPath).sort()) copyTree(path.join(hostPath, name));
  } else if (hostPath.endsWith(".py") || hostPath.endsWith(".json")) {
    const v = toVirtual(hostPath);
    mkdirp(path.posix.dirname(v));
    FS.writeFile(v, fs.readFileSync(hostPath));
  }
}
for (const sub of ["shared_model", "device", "host/dipcal/simboard/sensor", "tests/mp", "tests/ulab", "tools/mp_runner.py"]) {
  copyTree(path.join(root, sub));
}
function copyAll(hostDir, vdir) {
  mkdirp(vdir);
  for (const name of fs.readdirSync(hostDir).sort()) {
    const h = path.join(hostDir, name);
    if (fs.statSync(h).isDirectory()) copyAll(h, vdir + "/" + name);
    else FS.writeFile(vdir + "/" + name, fs.readFileSync(h));
  }
}
if (mpyDir !== null) copyAll(mpyDir, VROOT + "/mpy");
const vtargets = [];
for (const t of targets) {
  if (!fs.existsSync(t)) die(`no such test file or directory: ${t}`);
  copyTree(t);
  vtargets.push(toVirtual(t));
}
mkdirp("/work");

// ---- run -----------------------------------------------------------------
if (execFile !== null) {
  if (!fs.existsSync(execFile)) die(`no such script: ${execFile}`);
  const src = fs.readFileSync(execFile, "utf8");
  const pre = `import sys, os\nos.chdir("/work")\n` +
    ["/repo/tools", "/repo/device", "/repo/shared_model", ...(mpyDir !== null ? ["/repo/mpy"] : [])].map((p) => `sys.path.insert(0, ${JSON.stringify(p)})\n`).join("");
  try {
    mp.runPython(pre);
    mp.runPython(src);
    process.exitCode = 0;
  } catch (e) {
    err(`ulab_runner: Python raised: ${e && e.message ? e.message : e}`);
    process.exitCode = 1;
  }
  // no process.exit(): it would drop what a pipe has not yet taken of stdout (> 64 KB)
} else {
  runTests();
}

function runTests() {
const args = ["--root", VROOT, "--cwd", "/work", ...runnerArgs, ...vtargets];
const code = `
import sys
sys.path.insert(0, ${JSON.stringify(VROOT + "/tools")})
import mp_runner
_rc = mp_runner.main(${JSON.stringify(args)})
`;
let rc;
try {
  mp.runPython(code);
  rc = mp.globals.get("_rc");
} catch (e) {
  err(`ulab_runner: Python raised: ${e && e.message ? e.message : e}`);
  out("0 passed, 1 failed");
  rc = 1;
}
process.exitCode = rc === 0 ? 0 : 1;
}

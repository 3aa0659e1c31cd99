"""The self-contained ``plan.html`` page: meshcat's viewer plus a readout a reviewer can follow.

The page inlines meshcat's ``main.min.js`` (three.js included) and replays the recorded meshcat
commands; its own HTML, CSS and script are inline too, so it opens offline from disk. Around the
3D view:

- a title: scenario, robot, result (plan found / partial), steps, states, the smallest margin
  against slip against its threshold, the smallest CoM margin and largest torque ratio when the
  plan carries them (``"—"`` when it does not);
- a readout of the shown state: step k of n (k = the foot moves begun so far), phase (start,
  support, lift, swing, place) and the moving leg, state i of N, the state's smallest margin
  against slip N_i (Eq. 24), its CoM margin (m) and largest torque ratio max_j |tau_j| /
  tau_max_j, and per contact |F_i| (N) and N_i in the margin colours;
- a colour key of the margins and of the symbols (force arrow, friction cone, unloaded disc,
  tether cable);
- play / pause, previous / next state and step, a scrub slider, speed, loop; keys: space, the
  arrows, Home / End.

Playback (``stanceplan`` object of the page script): the page drives meshcat's animation clock
itself (``viewer.animator.seek``). It starts only when the page has loaded and drawn its first
frame, holds the start for 1 s, shows a support or swing state for ``MOVE_SECONDS`` and a
contact change (start, lift, place) for ``HOLD_SECONDS`` at 1x, holds the last state for 2 s,
then loops (or stops with "loop" off). Between two states meshcat interpolates the robot's and
the arrows' keys; the readout is the last state reached (``floor`` of the clock's frame), so it
matches the drawing exactly whenever the clock stands on a state (paused, stepped, held).
``window.stanceplanReady`` becomes true once the scene is
built, the camera fitted and the first frame drawn.

Camera: the default view of :mod:`planner.scene_camera`, refitted to the window's aspect
ratio on load and on resize (until the user turns the view; "reset view" restores it).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from planner.plan import Plan, PlanState

__all__ = [
    "HOLD_SECONDS",
    "MOVE_SECONDS",
    "frame_readouts",
    "page_html",
    "plan_title",
    "state_value",
]

MOVE_SECONDS = 0.1
HOLD_SECONDS = 0.7
_HOLD_PHASES = ("start", "lift", "place")


def state_value(state: PlanState, key: str) -> float | None:
    """A per-state number the plan may carry (``com_margin``, ``torque_ratio``), else ``None``.

    Read from the state's attribute of that name, or from a mapping ``state.extra``; a missing,
    non-numeric or non-finite value is ``None`` (shown as "—").
    """
    value = getattr(state, key, None)
    if value is None:
        extra = getattr(state, "extra", None)
        if isinstance(extra, Mapping):
            value = extra.get(key)
    return _number(value)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _contact_kind(contact) -> str:
    kind = getattr(contact, "kind", None)
    return "tether" if kind == "tether" else "foot"


def frame_readouts(plan: Plan, keep: Sequence[int], unloaded_below: float) -> list[dict]:
    """The readout of each drawn frame (module docstring): JSON-ready dicts.

    Keys: ``state`` (index into ``plan.states``), ``step`` (foot moves begun: the number of
    ``"lift"`` states up to this one), ``phase``, ``leg`` (the swing leg or ``None``),
    ``min_margin``, ``com_margin`` and ``torque_ratio`` (``None`` when absent), ``contacts``:
    ``[{"leg", "kind", "force" (|F_i|, N), "margin" (N_i), "unloaded"}]`` (a tether also has
    ``"max_tension"``), ``hold`` (seconds at 1x).
    """
    steps_begun = np.cumsum([s.phase == "lift" for s in plan.states])
    out = []
    for i in keep:
        s = plan.states[i]
        contacts = []
        for c, f, m in zip(s.contacts, s.forces, s.margins, strict=True):
            magnitude = float(np.linalg.norm(f))
            entry = {
                "leg": c.leg,
                "kind": _contact_kind(c),
                "force": round(magnitude, 3),
                "margin": round(float(m), 4),
                "unloaded": bool(magnitude < unloaded_below),
            }
            if entry["kind"] == "tether":
                entry["max_tension"] = _number(getattr(c, "max_tension", None))
            contacts.append(entry)
        out.append(
            {
                "state": int(i),
                "step": int(steps_begun[i]),
                "phase": s.phase,
                "leg": s.swing_leg,
                "min_margin": None if not len(s.margins) else float(np.min(s.margins)),
                "com_margin": state_value(s, "com_margin"),
                "torque_ratio": state_value(s, "torque_ratio"),
                "contacts": contacts,
                "hold": HOLD_SECONDS if s.phase in _HOLD_PHASES else MOVE_SECONDS,
            }
        )
    return out


def plan_title(plan: Plan) -> dict:
    """Title fields: scenario, robot, result and the plan-wide numbers (``None`` when absent)."""
    summary = plan.summary
    success = bool(summary.get("success", False))
    com = _number(summary.get("min_com_margin"))
    if com is None:
        values = [state_value(s, "com_margin") for s in plan.states]
        com = min((v for v in values if v is not None), default=None)
    torque = _number(summary.get("max_torque_ratio"))
    if torque is None:
        values = [state_value(s, "torque_ratio") for s in plan.states]
        torque = max((v for v in values if v is not None), default=None)
    steps = summary.get("steps")
    if not isinstance(steps, int) or isinstance(steps, bool):
        steps = int(sum(s.phase == "lift" for s in plan.states))
    return {
        "scenario": str(plan.scenario),
        "robot": str(plan.robot),
        "result": "plan found" if success else "no plan (partial)",
        "success": success,
        "steps": steps,
        "states": len(plan.states),
        "min_margin": None if not plan.states else _number(plan.min_margin),
        "margin_threshold": float(plan.margin_threshold),
        "min_com_margin": com,
        "com_margin_threshold": _com_threshold(plan),
        "max_torque_ratio": torque,
        "distance_to_goal": _number(summary.get("distance_to_goal")),
    }


def _com_threshold(plan: Plan) -> float | None:
    """The CoM margin every state must keep (``Plan.com_margin_threshold``, m); ``None`` when
    the plan has none (absent or 0)."""
    value = _number(getattr(plan, "com_margin_threshold", None))
    return value if value is not None and value > 0 else None


def _json(value: Any) -> str:
    """JSON safe inside a <script> element (no "</", no "<!--")."""
    text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def page_html(viewer_js: str, encoded_commands: Sequence[str], info: Mapping[str, Any]) -> str:
    """The page: meshcat's script, the base64 commands, the readout data ``info`` (JSON)."""
    title = info.get("title", {})
    heading = html.escape(
        f"{title.get('scenario', '?')} · {title.get('robot', '?')} · {title.get('result', '')}"
    )
    commands = ",\n".join(f'"{c}"' for c in encoded_commands)
    return (
        _TEMPLATE.replace("@TITLE@", heading)
        .replace("@CSS@", _CSS)
        .replace("@VIEWER_JS@", viewer_js.replace("</script", "<\\/script"))
        .replace("@COMMANDS@", commands)
        .replace("@INFO@", _json(dict(info)))
        .replace("@PAGE_JS@", _PAGE_JS)
    )


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>stanceplan: @TITLE@</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>@CSS@</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="sp-title" class="sp-panel"><div id="sp-heading">@TITLE@</div><div id="sp-sub"></div></div>
<div id="sp-readout" class="sp-panel">
 <div class="sp-row sp-big"><span id="sp-step"></span> · <span id="sp-phase"></span></div>
 <div class="sp-row sp-dim">state <span id="sp-state"></span></div>
 <table class="sp-table">
  <tr><td>min margin against slip</td><td id="sp-min-margin" class="sp-num"></td></tr>
  <tr><td>CoM margin</td><td id="sp-com-margin" class="sp-num"></td></tr>
  <tr><td>largest torque ratio</td><td id="sp-torque-ratio" class="sp-num"></td></tr>
 </table>
 <table class="sp-table" id="sp-contacts"></table>
</div>
<div id="sp-legend" class="sp-panel">
 <div class="sp-key-title">margin against slip N<sub>i</sub> (Eq. 24)</div>
 <div id="sp-bins"></div>
 <div class="sp-ticks"><span>0 slips</span><span>0.5</span><span>1 on the cone axis</span></div>
 <div class="sp-sym"><span class="sp-arrow"></span>contact force, coloured by N<sub>i</sub>;
  <span id="sp-force-scale"></span></div>
 <div class="sp-sym"><span class="sp-cone"></span>friction cone of a foot in contact</div>
 <div class="sp-sym"><span class="sp-disc"></span>foot in contact, unloaded (|F| &asymp; 0)</div>
 <div class="sp-sym" id="sp-tether-key"><span class="sp-cable"></span>tether cable, coloured by
  1 &minus; tension / max tension (red: at its limit)</div>
</div>
<div id="sp-controls" class="sp-panel">
 <button id="sp-first" title="first state (Home)">|&#x25C0;</button>
 <button id="sp-prev-step" title="previous step (Page Up)">&#x25C0;&#x25C0;</button>
 <button id="sp-prev" title="previous state (left arrow)">&#x25C0;</button>
 <button id="sp-play" title="play / pause (space)">&#x25B6;</button>
 <button id="sp-next" title="next state (right arrow)">&#x25B6;</button>
 <button id="sp-next-step" title="next step (Page Down)">&#x25B6;&#x25B6;</button>
 <button id="sp-last" title="last state (End)">&#x25B6;|</button>
 <input id="sp-scrub" type="range" min="0" max="0" value="0" step="1" aria-label="state">
 <label>speed <select id="sp-speed"><option value="0.25">0.25x</option>
  <option value="0.5">0.5x</option><option value="1" selected>1x</option>
  <option value="2">2x</option><option value="4">4x</option></select></label>
 <label><input id="sp-loop" type="checkbox" checked> loop</label>
 <button id="sp-reset-view" title="back to the default camera">reset view</button>
</div>
<script>
@VIEWER_JS@
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var stanceplanInfo = @INFO@;
var stanceplanCommands = [
@COMMANDS@
];
for (const text of stanceplanCommands) {
  const bytes = Uint8Array.from(atob(text), c => c.charCodeAt(0));
  viewer.handle_command_bytearray(bytes);
}
stanceplanCommands.length = 0;
</script>
<script>
@PAGE_JS@
</script>
</body>
</html>
"""

_CSS = """
body { margin: 0; font: 13px/1.35 system-ui, -apple-system, "Segoe UI", sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
.sp-panel { position: absolute; background: rgba(255, 255, 255, 0.88); color: #1c1c24;
  border-radius: 6px; box-shadow: 0 1px 4px rgba(0, 0, 0, 0.35); padding: 6px 10px; }
#sp-title { left: 10px; top: 10px; max-width: 60vw; }
#sp-heading { font-size: 17px; font-weight: 600; }
#sp-heading.sp-fail { color: #a02020; }
#sp-sub { color: #444; }
#sp-readout { left: 10px; top: 74px; min-width: 250px; }
.sp-big { font-size: 15px; font-weight: 600; }
.sp-dim { color: #555; }
.sp-table { border-collapse: collapse; margin-top: 3px; }
.sp-table td { padding: 0 6px 0 0; white-space: nowrap; }
.sp-num { text-align: right; font-variant-numeric: tabular-nums; font-weight: 600; }
.sp-chip { display: inline-block; width: 10px; height: 10px; border-radius: 2px;
  margin-right: 4px; vertical-align: -1px; border: 1px solid #888; }
.sp-r { text-align: right; }
#sp-contacts { margin-top: 5px; }
#sp-legend { right: 10px; bottom: 58px; width: 270px; }
.sp-key-title { font-weight: 600; }
#sp-bins { display: flex; height: 12px; margin-top: 3px; }
#sp-bins span { flex: 1; }
.sp-ticks { display: flex; justify-content: space-between; color: #444; font-size: 11px; }
.sp-sym { margin-top: 3px; }
.sp-arrow, .sp-cone, .sp-disc, .sp-cable { display: inline-block; margin-right: 6px;
  vertical-align: middle; }
.sp-arrow { width: 22px; height: 4px; background: #2fa83a; position: relative; }
.sp-arrow::after { content: ""; position: absolute; right: -7px; top: -4px;
  border-left: 8px solid #2fa83a; border-top: 6px solid transparent;
  border-bottom: 6px solid transparent; }
.sp-cone { width: 0; height: 0; border-left: 9px solid transparent;
  border-right: 9px solid transparent; border-top: 14px solid rgba(64, 160, 255, 0.6); }
.sp-disc { width: 16px; height: 6px; border-radius: 50%; background: #f4f4f4;
  border: 1px solid #888; }
.sp-cable { width: 22px; height: 2px; background: #8a5a20; }
#sp-controls { left: 50%; transform: translateX(-50%); bottom: 10px; display: flex;
  align-items: center; gap: 6px; white-space: nowrap; }
#sp-controls button { font-size: 14px; min-width: 30px; height: 28px; cursor: pointer; }
#sp-play { min-width: 44px; font-weight: 700; }
#sp-scrub { width: min(34vw, 420px); }
"""

_PAGE_JS = r"""
(function () {
  "use strict";
  const info = stanceplanInfo;
  const frames = info.frames;
  const n = frames.length;
  const fps = info.fps;
  const THREE = MeshCat.THREE;
  const $ = (id) => document.getElementById(id);
  const DASH = "\u2014";
  const fmt = (v, digits, unit) =>
    v === null || v === undefined ? DASH : v.toFixed(digits) + (unit || "");
  const binColor = (m) => {
    const bins = info.legend.bins;
    const b = Math.min(bins.length - 1, Math.max(0, Math.floor(m * bins.length)));
    return bins[b];
  };

  // title and legend
  const t = info.title;
  if (!t.success) $("sp-heading").classList.add("sp-fail");
  const sub = [
    t.steps + " steps, " + t.states + " states",
    "min margin " + fmt(t.min_margin, 3) + " (threshold " + t.margin_threshold.toFixed(3) + ")",
    "min CoM margin " + fmt(t.min_com_margin, 3, " m") + (t.com_margin_threshold === null
      ? "" : " (threshold " + t.com_margin_threshold.toFixed(3) + " m)"),
    "max torque ratio " + fmt(t.max_torque_ratio, 3),
  ];
  if (!t.success && t.distance_to_goal !== null)
    sub.push(t.distance_to_goal.toFixed(3) + " m from the goal");
  $("sp-sub").textContent = sub.join(" · ");
  for (const color of info.legend.bins) {
    const s = document.createElement("span");
    s.style.background = color;
    $("sp-bins").appendChild(s);
  }
  $("sp-force-scale").textContent = info.legend.force_scale;
  if (!info.legend.tethers) $("sp-tether-key").style.display = "none";

  // readout of frame i
  let shown = -1;
  function readout(i) {
    const f = frames[i];
    shown = i;
    $("sp-step").textContent = "step " + f.step + " of " + t.steps;
    $("sp-step").dataset.step = f.step;
    $("sp-phase").textContent = f.phase + (f.leg && f.phase !== "support" ? " " + f.leg : "");
    $("sp-phase").dataset.phase = f.phase;
    $("sp-state").textContent = (f.state + 1) + " of " + t.states;
    $("sp-state").dataset.state = f.state;
    $("sp-min-margin").textContent = fmt(f.min_margin, 3);
    $("sp-com-margin").textContent = fmt(f.com_margin, 3, " m");
    $("sp-torque-ratio").textContent = fmt(f.torque_ratio, 3);
    const rows = ["<tr class='sp-dim'><td>contact</td><td class='sp-r'>|F|</td>" +
      "<td class='sp-r'>N<sub>i</sub></td><td></td></tr>"];
    for (const c of f.contacts) {
      const color = c.unloaded ? "#f4f4f4" : binColor(c.margin);
      rows.push("<tr data-leg='" + c.leg + "'><td><span class='sp-chip' style='background:" +
        color + "'></span>" + c.leg + (c.kind === "tether" ? " (tether)" : "") +
        "</td><td class='sp-num'>" + c.force.toFixed(1) + " N" +
        (c.kind === "tether" && c.max_tension ? " of " + c.max_tension.toFixed(0) + " N" : "") +
        "</td><td class='sp-num'>" +
        c.margin.toFixed(3) + "</td><td class='sp-dim'>" + (c.unloaded ? "unloaded" : "") +
        "</td></tr>");
    }
    if (f.leg && f.phase !== "support" && f.phase !== "start" && f.phase !== "place")
      rows.push("<tr><td class='sp-dim'>" + f.leg +
        "</td><td class='sp-dim' colspan=3>in the air</td></tr>");
    $("sp-contacts").innerHTML = rows.join("");
    $("sp-scrub").value = i;
  }

  // camera: fit the framed points into the part of the window the panels leave free
  const cam = info.camera;
  let userMoved = false;
  // the followed target of the shown frame, relative to the scene's origin
  const camBase = cam.targets ? new THREE.Vector3(...cam.targets[0]) : new THREE.Vector3();
  function follow(x) {                  // move camera and orbit target along with the robot
    if (!cam.targets) return;
    const i = Math.floor(x), j = Math.min(n - 1, i + 1), u = x - i;
    const a = cam.targets[i], b = cam.targets[j];
    const next = new THREE.Vector3(...a.map((v, k) => v + u * (b[k] - v)));
    const delta = next.clone().sub(camBase);
    const shiftThree = new THREE.Vector3(delta.x, delta.z, -delta.y);
    viewer.camera.position.add(shiftThree);
    viewer.controls.target.add(shiftThree);
    camBase.copy(next);
    viewer.set_dirty();
  }
  function freeWindow() {          // NDC rectangle [a, b] x [c, d] not covered by the panels
    const W = Math.max(1, viewer.dom_element.offsetWidth), H = Math.max(1, window.innerHeight);
    let left = $("sp-readout").getBoundingClientRect().right + 8;
    if (left > 0.45 * W) left = 8;  // a narrow window: the panels lie over the view
    let bottom = $("sp-controls").getBoundingClientRect().top - 8;
    if (bottom < 0.55 * H) bottom = H - 8;
    return { a: (2 * left) / W - 1, b: 1 - 16 / W, c: 1 - (2 * bottom) / H, d: 1 - 16 / H };
  }
  function shift(xz, lo, hi, tan, D) {  // lateral pan s with lo <= (x - s) / (tan (D - z)) <= hi
    let sMin = -Infinity, sMax = Infinity;
    for (const [x, z] of xz) {
      const depth = D - z;
      if (depth <= 1e-6) return null;
      sMin = Math.max(sMin, x - hi * tan * depth);
      sMax = Math.min(sMax, x - lo * tan * depth);
    }
    return sMin <= sMax ? 0.5 * (sMin + sMax) : null;
  }
  function fitCamera() {
    const camera = viewer.camera;
    const d = new THREE.Vector3(...cam.direction);
    const right = new THREE.Vector3(0, 0, 1).cross(d);
    if (right.length() < 1e-9) right.set(1, 0, 0);
    right.normalize();
    const up = new THREE.Vector3().crossVectors(d, right).normalize();
    const W = Math.max(1, viewer.dom_element.offsetWidth), H = Math.max(1, window.innerHeight);
    const tanV = Math.tan((cam.fov * Math.PI) / 360), tanH = (W / H) * tanV;
    const w = freeWindow(), m = cam.margin;
    const shrink = (lo, hi) => {
      const mid = (lo + hi) / 2, half = (hi - lo) / (2 * m);
      return [mid - half, mid + half];
    };
    const [a, b] = shrink(w.a, w.b), [c, dd] = shrink(w.c, w.d);
    const q = new THREE.Vector3();
    const xr = [], xu = [];
    let zMax = -Infinity;
    for (const o of cam.offsets) {
      q.set(o[0], o[1], o[2]);
      const z = q.dot(d);
      xr.push([q.dot(right), z]);
      xu.push([q.dot(up), z]);
      zMax = Math.max(zMax, z);
    }
    const ok = (D) => shift(xr, a, b, tanH, D) !== null && shift(xu, c, dd, tanV, D) !== null;
    let lo = Math.max(zMax, 0) + 1e-3, hi = Math.max(2 * lo, 0.1);
    while (!ok(hi) && hi < 1e4) hi *= 2;
    for (let k = 0; k < 50; k++) {
      const mid = 0.5 * (lo + hi);
      if (ok(mid)) hi = mid; else lo = mid;
    }
    const D = hi, sr = shift(xr, a, b, tanH, D) || 0, su = shift(xu, c, dd, tanV, D) || 0;
    const pan = right.clone().multiplyScalar(sr).add(up.clone().multiplyScalar(su));
    pan.add(camBase);
    const eye = pan.clone().add(d.clone().multiplyScalar(D));
    // the rig is three.js' y-up world: (x, z, -y) of a point of the (moved) meshcat scene
    camera.position.set(eye.x, eye.z, -eye.y);
    viewer.controls.target.set(pan.x, pan.z, -pan.y);
    camera.fov = cam.fov;
    camera.updateProjectionMatrix();
    viewer.controls.update();
    viewer.set_dirty();
  }
  viewer.controls.addEventListener("start", () => { userMoved = true; });
  new ResizeObserver(() => { if (!userMoved) fitCamera(); }).observe($("sp-readout"));
  window.addEventListener("resize", () => { if (!userMoved) setTimeout(fitCamera, 0); });

  // playback: f is the frame position (float), the animation time is f / fps
  let f = 0, playing = false, last = null, hold = 1.0;
  const speedOf = () => parseFloat($("sp-speed").value);
  function show(x) {
    f = Math.max(0, Math.min(n - 1, x));
    // +0.1 ms: the clips store key times as float32, so frame k's key may lie just after k / fps
    viewer.animator.seek(f / fps + 1e-4);
    follow(f);
    const i = Math.min(n - 1, Math.floor(f + 1e-6));
    if (i !== shown) readout(i);
  }
  function setPlaying(p) {
    playing = p;
    last = null;
    $("sp-play").textContent = p ? "||" : "\u25B6";
  }
  function tick(now) {
    requestAnimationFrame(tick);
    if (!playing) return;
    if (last === null) { last = now; return; }
    let dt = Math.min(0.25, (now - last) / 1000) * speedOf();
    last = now;
    if (hold > 0) { hold -= dt; return; }
    if (f >= n - 1) {
      if ($("sp-loop").checked) { show(0); hold = 1.0; } else { setPlaying(false); }
      return;
    }
    let x = f;
    while (dt > 0 && x < n - 1) {
      const i = Math.floor(x + 1e-9);
      const rate = 1 / frames[i].hold;           // frames per second at this frame
      const toNext = (i + 1 - x) / rate;
      if (dt < toNext) { x += dt * rate; dt = 0; } else { x = i + 1; dt -= toNext; }
    }
    show(x);
    if (f >= n - 1) hold = 2.0;
  }
  const stepStart = (i, dir) => {   // the first frame of the previous / next step
    const s = frames[i].step;
    let j = i;
    if (dir > 0) { while (j < n - 1 && frames[j].step === s) j++; }
    else {
      while (j > 0 && frames[j - 1].step === s) j--;
      if (j === i && j > 0) {
        const s2 = frames[j - 1].step;
        j--;
        while (j > 0 && frames[j - 1].step === s2) j--;
      }
    }
    return j;
  };
  const go = (i) => { setPlaying(false); show(i); };
  $("sp-play").onclick = () => {
    if (!playing && f >= n - 1) { show(0); hold = 0.5; }
    setPlaying(!playing);
  };
  $("sp-prev").onclick = () => go(Math.ceil(f - 1e-6) - 1);
  $("sp-next").onclick = () => go(Math.floor(f + 1e-6) + 1);
  $("sp-first").onclick = () => go(0);
  $("sp-last").onclick = () => go(n - 1);
  $("sp-prev-step").onclick = () => go(stepStart(Math.floor(f + 1e-6), -1));
  $("sp-next-step").onclick = () => go(stepStart(Math.floor(f + 1e-6), +1));
  $("sp-scrub").max = n - 1;
  $("sp-scrub").oninput = (e) => go(parseInt(e.target.value, 10));
  $("sp-reset-view").onclick = () => { userMoved = false; fitCamera(); };
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && e.target.type !== "range") return;
    const keys = { " ": "sp-play", ArrowLeft: "sp-prev", ArrowRight: "sp-next", Home: "sp-first",
                   End: "sp-last", PageUp: "sp-prev-step", PageDown: "sp-next-step" };
    if (keys[e.key]) { e.preventDefault(); $(keys[e.key]).click(); }
  });

  // the page API (used by the browser test; handy in the console)
  window.stanceplan = {
    frames: frames,
    info: info,
    showFrame: (i) => go(i),
    showState: (s) => {
      let best = 0;
      for (let i = 0; i < n; i++) if (frames[i].state <= s) best = i;
      go(best);
      return best;
    },
    play: () => setPlaying(true),
    pause: () => setPlaying(false),
    isPlaying: () => playing,
    frame: () => shown,
    fitCamera: fitCamera,
  };

  function stackPanels() {          // the readout right below the title, however tall it is
    $("sp-readout").style.top = $("sp-title").getBoundingClientRect().bottom + 8 + "px";
  }
  window.addEventListener("resize", stackPanels);

  function start() {
    stackPanels();
    // activate meshcat's animation actions without its clock: the page seeks them itself
    viewer.animator.play();
    viewer.animator.pause();
    viewer.set_3d_pane_size();
    fitCamera();
    show(0);
    requestAnimationFrame(() => requestAnimationFrame(() => {
      window.stanceplanReady = true;
      if (info.autoplay) setPlaying(true);
      requestAnimationFrame(tick);
    }));
  }
  if (document.readyState === "complete") start(); else window.addEventListener("load", start);
})();
"""

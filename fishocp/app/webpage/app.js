// fishocp planner: the page over fishocp's HTTP API (fishocp/app.py).  The page holds a problem
// document (the dict a problem file parses to); the server validates it and does all the work.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";
// the fish's outline in its body frame [m]: nose 0.13 m ahead of the centre of mass, the tail's
// tip l1 + l2 = 0.12 m behind it (Table I)
const FISH = [[0.13, 0], [0.07, 0.028], [0.0, 0.032], [-0.07, 0.012], [-0.12, 0.032],
              [-0.105, 0], [-0.12, -0.032], [-0.07, -0.012], [0.0, -0.032], [0.07, -0.028]];
const FISH_MIN_PX = 26;          // smaller than this at the zoom: drawn enlarged, and said
const DEFAULT_SPEED = 0.02;      // a drawn path's speed until one is given [m/s]
const PAPER_TANK = [5.0, 1.0];   // the paper's tank [m]
const S = {
  doc: null, file: null, schema: {}, preview: null, answer: null, answerVersion: -1,
  version: 0, previewSeq: 0, job: null, drawing: false, drawn: false, points: [],
  speed: DEFAULT_SPEED, fileLaw: null, fileTank: null, poseSet: false, view: null, drag: null,
  page: Math.random().toString(36).slice(2),
};
const $ = (id) => document.getElementById(id);
const esc = (t) => String(t).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));
const r4 = (v) => Math.round(v * 1e4) / 1e4;
const num = (v) => (v === "" || v === null || v === undefined) ? null : Number(v);

// ----------------------------------------------------------------------------- server
async function api(method, url, body) {
  const opt = {method, headers: {}};
  if (body !== undefined) { opt.body = JSON.stringify(body); opt.headers["Content-Type"] = "application/json"; }
  const r = await fetch(url, opt);
  const type = r.headers.get("Content-Type") || "";
  const data = type.includes("json") ? await r.json() : await r.text();
  if (!r.ok) throw new Error((data && data.error) || `HTTP ${r.status}`);
  return data;
}
const fileQuery = () => S.file ? `?file=${encodeURIComponent(S.file)}` : "";

// ----------------------------------------------------------------------------- the document
function defaultDoc() {
  return {name: "drawn", horizon_s: 10, tolerance_m: 0.01,
          initial_state: {X: 0.0, Y: 0.0, psi_deg: 0},
          tail: {stall_deg: 30, max_rate_deg_s: 200, law: freeSinusoid(1.0)}};
}
function freeSinusoid(f) {
  return {type: "sinusoid", offset_deg: "free", amplitude_deg: "free", frequency_hz: f, phase_deg: "free"};
}
function isFreeSinusoid(law) {
  return law && law.type === "sinusoid" && law.offset_deg === "free" && law.amplitude_deg === "free" &&
         law.phase_deg === "free" && typeof law.frequency_hz === "number";
}
function setDoc(doc, file) {
  S.doc = doc; S.file = file; S.points = []; S.drawing = false; S.drawn = false;
  S.fileLaw = doc.tail && doc.tail.law ? JSON.parse(JSON.stringify(doc.tail.law)) : null;
  S.fileTank = doc.tank || null; S.poseSet = false; S.view = null;
  S.speed = (doc.path && typeof doc.path.speed === "number") ? doc.path.speed : DEFAULT_SPEED;
  clearAnswer();
  syncControls();
  changed(true);
}
function pose() {
  const s = S.doc.initial_state;
  if (s === "free") return null;
  if (s === undefined || s === "rest") return {X: 0, Y: 0, psi_deg: 0};
  return {X: s.X || 0, Y: s.Y || 0, psi_deg: s.psi_deg || 0};
}
function setPose(p) {
  const s = S.doc.initial_state;
  const base = (s && typeof s === "object") ? s : {};
  S.doc.initial_state = Object.assign({}, base, {X: r4(p.X), Y: r4(p.Y), psi_deg: Math.round(p.psi_deg * 10) / 10});
}
function drawnPath() {
  const pts = S.points;
  if (pts.length < 2) { delete S.doc.path; return; }
  if ($("timing").value === "free") {
    const vmax = num($("speed-max").value) ?? 0.1;
    S.doc.path = {type: "waypoints", timing: "free", points: pts.map((p) => [r4(p[0]), r4(p[1])]),
                  speed_range: [0, vmax]};
    return;
  }
  let t = 0;
  const rows = pts.map((p, i) => {
    if (i > 0) t += Math.hypot(p[0] - pts[i - 1][0], p[1] - pts[i - 1][1]) / S.speed;
    return [Math.round(t * 1000) / 1000, r4(p[0]), r4(p[1])];
  });
  S.doc.path = {type: "waypoints", points: rows, fit: pts.length >= 4 ? "cubic" : "linear"};
  S.doc.horizon_s = Math.floor(rows[rows.length - 1][0] * 100) / 100;
}

// ----------------------------------------------------------------------------- controls
function syncControls() {
  const d = S.doc, p = d.path || {}, law = (d.tail || {}).law;
  $("name").value = d.name || "";
  const kinds = {waypoints: "waypoints", csv: "a CSV file"};
  $("path-kind").textContent = S.drawn ? `drawn: ${S.points.length} waypoint(s)` +
      (S.drawing ? " — click in the tank to add more" : "") :
      (d.path ? `${kinds[p.type] || p.type}${S.file ? " from " + S.file : ""}` : "no path yet: draw one or load a problem");
  $("timing").value = p.timing === "free" ? "free" : "fixed";
  $("timing").disabled = !S.drawn;
  const fixed = $("timing").value === "fixed";
  $("speed").value = S.drawn ? S.speed : (typeof p.speed === "number" ? p.speed : "");
  $("speed").disabled = !fixed || !(S.drawn || typeof p.speed === "number");
  $("speed-max").value = p.timing === "free" ? (p.speed_range || [0, 0.1])[1] : "";
  $("speed-max").disabled = p.timing !== "free";
  $("horizon").value = d.horizon_s ?? "";
  $("horizon").disabled = S.drawn && fixed;
  $("tolerance").value = d.tolerance_m ?? 0.01;
  const ps = pose();
  $("start").value = ps ? "rest" : "free";
  for (const [id, k] of [["x0", "X"], ["y0", "Y"], ["psi0", "psi_deg"]]) {
    $(id).value = ps ? ps[k] : ""; $(id).disabled = !ps;
  }
  const lawKind = isFreeSinusoid(law) ? "sinusoid" : (law && law.type === "free" ? "free" : "file");
  $("law").value = lawKind;
  $("law").querySelector("option[value=file]").disabled = !S.fileLaw || isFreeSinusoid(S.fileLaw) || S.fileLaw.type === "free";
  $("freq").value = lawKind === "sinusoid" ? law.frequency_hz : "";
  $("freq").disabled = lawKind !== "sinusoid";
  const st = (d.tail || {}).stall_deg;
  $("stall").value = Array.isArray(st) ? st.join(", ") : (st ?? 30);
  $("rate").value = (d.tail || {}).max_rate_deg_s ?? "";
  $("tank").checked = !!d.tank;
  $("undo").disabled = !S.drawn || !S.points.length;
  $("draw").textContent = S.drawing ? "Finish drawing" : "Draw a path";
}
function limits() {   // the schema's ranges on the inputs (the server checks them again)
  const map = {"horizon": "horizon_s", "tolerance": "tolerance_m", "speed": "path.speed",
               "x0": "initial_state.X", "y0": "initial_state.Y", "psi0": "initial_state.psi_deg",
               "freq": "tail.law.frequency_hz", "rate": "tail.max_rate_deg_s"};
  for (const [id, key] of Object.entries(map)) {
    const k = S.schema[key]; if (!k) continue;
    if (k.lo !== null) $(id).min = k.lo;
    if (k.hi !== null) $(id).max = k.hi;
    $(id).title = `${key}: ${k.allowed} (default ${k.default}) — ${k.meaning}`;
  }
  const st = S.schema["tail.stall_deg"];
  if (st) $("stall").title = `tail.stall_deg: ${st.allowed} — ${st.meaning}`;
}
function readControls(id) {
  const d = S.doc;
  d.tail = d.tail || {};
  switch (id) {
    case "name": d.name = $("name").value; break;
    case "timing": drawnPath(); if ($("timing").value === "free" && !(d.horizon_s > 0)) d.horizon_s = 30; break;
    case "speed":
      if (S.drawn) { S.speed = num($("speed").value) || DEFAULT_SPEED; drawnPath(); }
      else if (d.path) d.path.speed = num($("speed").value);
      break;
    case "speed-max": if (S.drawn) drawnPath(); else if (d.path) d.path.speed_range = [0, num($("speed-max").value)]; break;
    case "horizon": d.horizon_s = num($("horizon").value); break;
    case "tolerance": d.tolerance_m = num($("tolerance").value); break;
    case "start":
      if ($("start").value === "free") d.initial_state = "free";
      else setPose(pose() || {X: 0, Y: 0, psi_deg: 0});
      break;
    case "x0": case "y0": case "psi0": {
      const p = pose() || {X: 0, Y: 0, psi_deg: 0};
      setPose({X: num($("x0").value) ?? p.X, Y: num($("y0").value) ?? p.Y, psi_deg: num($("psi0").value) ?? p.psi_deg});
      S.poseSet = true; break;
    }
    case "law": {
      const v = $("law").value;
      d.tail.law = v === "free" ? {type: "free"} : v === "file" ? JSON.parse(JSON.stringify(S.fileLaw)) :
        freeSinusoid(num($("freq").value) || (S.fileLaw && typeof S.fileLaw.frequency_hz === "number" ? S.fileLaw.frequency_hz : 1.0));
      break;
    }
    case "freq": if (isFreeSinusoid(d.tail.law)) d.tail.law.frequency_hz = num($("freq").value); break;
    case "stall": {
      const parts = $("stall").value.split(",").map((v) => v.trim()).filter((v) => v !== "");
      d.tail.stall_deg = parts.length === 2 ? parts.map(Number) : (parts.length ? Number(parts[0]) : 30);
      break;
    }
    case "rate": if ($("rate").value === "") delete d.tail.max_rate_deg_s; else d.tail.max_rate_deg_s = num($("rate").value); break;
    case "tank":
      if ($("tank").checked) d.tank = S.fileTank || paperTank(); else { S.fileTank = d.tank || S.fileTank; delete d.tank; }
      break;
  }
  syncControls();
  changed(id === "tank");
}
function paperTank() {   // the paper's tank, centred on the path (or the origin)
  const b = bounds(false);
  const cx = b ? (b[0] + b[1]) / 2 : 0, cy = b ? (b[2] + b[3]) / 2 : 0;
  return {x: [r4(cx - PAPER_TANK[0] / 2), r4(cx + PAPER_TANK[0] / 2)], y: [r4(cy - PAPER_TANK[1] / 2), r4(cy + PAPER_TANK[1] / 2)]};
}

// ----------------------------------------------------------------------------- changes
let previewTimer = null;
function changed(refit) {
  S.version += 1;
  markStale();
  clearTimeout(previewTimer);
  previewTimer = setTimeout(() => runPreview(refit), 150);
  render();
}
async function runPreview(refit) {
  const seq = ++S.previewSeq;
  try {
    const p = await api("POST", "/api/preview" + fileQuery(), S.doc);
    if (seq !== S.previewSeq) return;          // a newer edit is on its way
    S.preview = p;
    if (S.inputError) { S.inputError = false; showVerdict(); }
  } catch (e) {
    if (seq !== S.previewSeq) return;
    S.preview = null; S.inputError = true;
    setVerdict("error", esc(e.message));
  }
  if (refit || !S.view) S.view = null;
  render();
}
function markStale() {
  $("verdict").classList.toggle("stale", S.answer !== null && S.version !== S.answerVersion);
}
function clearAnswer() {
  S.answer = null; S.answerVersion = -1;
  setVerdict("none", "Press Check for the verdict, or Solve for the servo files too.");
  $("suggestion").textContent = ""; $("progress").textContent = "";
  for (const id of ["download-servo", "download-servo-h", "download-report"]) {
    $(id).classList.add("disabled"); $(id).removeAttribute("href");
  }
  $("files-note").textContent = "Solve to get the servo files and the report.";
}
function setVerdict(status, html) {
  $("verdict").dataset.status = status;
  $("verdict").innerHTML = html;
  markStale();
}
function showVerdict() {
  const a = S.answer;
  if (!a) { setVerdict("none", "Press Check for the verdict, or Solve for the servo files too."); return; }
  const stale = S.version !== S.answerVersion ? ' <i>(the problem has changed since: press Check again)</i>' : "";
  const details = a.details ? `<details><summary>details</summary>${esc(a.details)}</details>` : "";
  setVerdict(a.status, `<b>${esc(a.status)}</b>${esc(a.line)}${stale}${details}`);
  // an infeasible time-stamped path: the fastest speed found swimmable, or what was searched
  $("suggestion").textContent = !a.suggestion ? "" :
    (a.suggestion.startsWith("swimmable") ? "What to change: " : "Searched slower speeds: ") + a.suggestion + ".";
}

// ----------------------------------------------------------------------------- jobs
async function submit(kind) {
  if (S.inputError) return;
  let r;
  try {
    r = await api("POST", "/api/jobs", {kind, problem: S.doc, page: S.page, file: S.file,
                                        suggest: $("suggest").checked});
  } catch (e) { setVerdict("error", esc(e.message)); return; }
  S.job = {id: r.id, kind, version: S.version};
  setVerdict("running", `<b>${kind === "solve" ? "solving" : "checking"}</b>…`);
  $("suggestion").textContent = "";
  $("cancel").disabled = false;
  poll(r.id);
}
async function poll(id) {
  let r;
  try { r = await api("GET", `/api/jobs/${id}`); } catch (e) { r = {state: "failed", error: e.message}; }
  if (!S.job || S.job.id !== id) return;      // a newer job: this answer is never shown
  const el = r.elapsed_s != null ? `${r.elapsed_s.toFixed(0)} s: ` : "";
  $("progress").textContent = r.state === "queued" ? "waiting for another job to finish…" : el + (r.progress || "starting");
  if (r.state === "queued" || r.state === "running") { setTimeout(() => poll(id), 400); return; }
  const job = S.job; S.job = null; $("cancel").disabled = true;
  S.finished = (S.finished || 0) + 1;
  if (r.state === "done") {
    S.answer = r.answer; S.answerVersion = job.version;
    showVerdict();
    $("progress").textContent = `${job.kind} done in ${r.elapsed_s.toFixed(1)} s`;
    const files = r.answer.files || {};
    const links = {"download-servo": "servo.csv", "download-servo-h": "servo.h", "download-report": "report.md"};
    for (const [lid, name] of Object.entries(links)) {
      const ok = job.kind === "solve" && files[name];
      $(lid).classList.toggle("disabled", !ok);
      if (ok) { $(lid).href = `/api/jobs/${id}/files/${name}`; $(lid).setAttribute("download", name); }
    }
    $("files-note").textContent = job.kind === "solve" ? (files["servo.csv"] ? "the certified frames, as `fishocp solve` writes them" : "no servo file: the solve was undecided") : "Solve to get the servo files and the report.";
    S.view = null;
  } else if (r.state === "error" || r.state === "failed") {
    setVerdict("error", esc(r.error));
  } else {
    setVerdict("none", `the ${job.kind} was ${r.state}`);
  }
  $("verdict").dataset.answered = S.finished;     // for scripts: how many jobs have ended
  render();
}
async function cancel() {
  if (!S.job) return;
  const id = S.job.id;
  try { await api("DELETE", `/api/jobs/${id}`); } catch (e) { /* finished meanwhile */ }
}
async function downloadYaml() {
  let text;
  try { text = await api("POST", "/api/yaml" + fileQuery(), S.doc); }
  catch (e) { setVerdict("error", esc(e.message)); return; }
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], {type: "application/x-yaml"}));
  a.download = `${S.doc.name || "problem"}.yaml`;
  document.body.appendChild(a); a.click(); a.remove();
}

// ----------------------------------------------------------------------------- drawing
function bounds(withTank) {
  let b = null;
  const add = (x, y) => {
    if (x === null || y === null || !isFinite(x) || !isFinite(y)) return;
    b = b ? [Math.min(b[0], x), Math.max(b[1], x), Math.min(b[2], y), Math.max(b[3], y)] : [x, x, y, y];
  };
  const d = S.preview && S.preview.desired;
  if (d) d.X.forEach((x, i) => add(x, d.Y[i]));
  S.points.forEach((p) => add(p[0], p[1]));
  const a = S.answer && S.answer.plan;
  if (a) a.X.forEach((x, i) => add(x, a.Y[i]));
  const ps = S.doc && pose();
  if (ps) add(ps.X, ps.Y);
  if (withTank && S.doc && S.doc.tank) { add(S.doc.tank.x[0], S.doc.tank.y[0]); add(S.doc.tank.x[1], S.doc.tank.y[1]); }
  return b;
}
function fitView(W, H) {
  let b = bounds(true);
  if (!b) { const t = paperTank(); b = [t.x[0], t.x[1], t.y[0], t.y[1]]; }
  const pad = 0.08 * Math.max(b[1] - b[0], b[3] - b[2]) + 0.05;
  const w = b[1] - b[0] + 2 * pad, h = b[3] - b[2] + 2 * pad;
  return {cx: (b[0] + b[1]) / 2, cy: (b[2] + b[3]) / 2, k: Math.min(W / w, H / h)};
}
function el(name, attrs, text) {
  const e = document.createElementNS(SVGNS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
function polyline(svg, X, Y, tx, attrs) {   // NaN breaks the line
  let pts = [];
  const flush = () => { if (pts.length > 1) svg.appendChild(el("polyline", Object.assign({points: pts.join(" "), fill: "none"}, attrs))); pts = []; };
  X.forEach((x, i) => {
    if (x === null || Y[i] === null) { flush(); return; }
    const [px, py] = tx(x, Y[i]); pts.push(`${px.toFixed(1)},${py.toFixed(1)}`);
  });
  flush();
}
function niceStep(span, n) {
  const raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  return [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw);
}
function render() {
  const svg = $("path-plot"), W = +svg.getAttribute("width"), H = +svg.getAttribute("height");
  if (!S.doc) return;
  if (!S.view) S.view = fitView(W, H);
  const {cx, cy, k} = S.view;
  const tx = (x, y) => [W / 2 + (x - cx) * k, H / 2 - (y - cy) * k];
  const inv = (px, py) => [cx + (px - W / 2) / k, cy - (py - H / 2) / k];
  S.tx = tx; S.inv = inv;
  svg.classList.toggle("drawing", S.drawing);
  svg.replaceChildren();
  const legend = [];
  // grid
  const [x0, y1] = inv(0, 0), [x1, y0] = inv(W, H), step = niceStep(x1 - x0, 10);
  for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
    const [px] = tx(x, 0);
    svg.appendChild(el("line", {x1: px, x2: px, y1: 0, y2: H, stroke: "#eef0f3"}));
    svg.appendChild(el("text", {x: px + 2, y: H - 3, "font-size": 10, fill: "#99a"}, +x.toFixed(3)));
  }
  for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
    const [, py] = tx(0, y);
    svg.appendChild(el("line", {x1: 0, x2: W, y1: py, y2: py, stroke: "#eef0f3"}));
    svg.appendChild(el("text", {x: 2, y: py - 2, "font-size": 10, fill: "#99a"}, +y.toFixed(3)));
  }
  // the tank
  const tank = S.preview && S.preview.tank;
  if (tank) {
    const [ax, ay] = tx(tank.x[0], tank.y[1]), [bx, by] = tx(tank.x[1], tank.y[0]);
    svg.appendChild(el("rect", {x: ax, y: ay, width: bx - ax, height: by - ay, fill: "none", stroke: "#333", "stroke-width": 3}));
    const m = tank.inset_m;
    if (m > 0) {
      const [cxa, cya] = tx(tank.x[0] + m, tank.y[1] - m), [cxb, cyb] = tx(tank.x[1] - m, tank.y[0] + m);
      svg.appendChild(el("rect", {x: cxa, y: cya, width: Math.max(0, cxb - cxa), height: Math.max(0, cyb - cya), fill: "none", stroke: "#e08a00", "stroke-dasharray": "6 4"}));
    }
    for (const o of tank.obstacles) {
      const [ox, oy] = tx(o.center[0], o.center[1]);
      svg.appendChild(el("circle", {cx: ox, cy: oy, r: o.radius * k, fill: "#bbb", stroke: "#555"}));
      svg.appendChild(el("circle", {cx: ox, cy: oy, r: (o.radius + m) * k, fill: "none", stroke: "#e08a00", "stroke-dasharray": "6 4"}));
    }
    legend.push(["#333", "walls"], ["#e08a00", `margin ${(m * 1000).toFixed(0)} mm (the centre of mass stays inside)`, "6 4"]);
  } else {
    legend.push(["#bbb", "no tank in this problem: walls not checked"]);
  }
  // the desired path and the drawn waypoints
  const d = S.preview && S.preview.desired;
  if (d) { polyline(svg, d.X, d.Y, tx, {stroke: "#222", "stroke-width": 1.6, "stroke-dasharray": "5 3"}); legend.push(["#222", "desired path", "5 3"]); }
  S.points.forEach((p) => { const [px, py] = tx(p[0], p[1]); svg.appendChild(el("circle", {cx: px, cy: py, r: 3.5, fill: "#fff", stroke: "#222"})); });
  // the fish at its start pose (drag it; the ring ahead turns it)
  const ps = pose();
  if (ps) {
    const len = 0.25 * k, f = Math.max(1, FISH_MIN_PX / len), c = Math.cos(ps.psi_deg * Math.PI / 180), s = Math.sin(ps.psi_deg * Math.PI / 180);
    const pts = FISH.map(([bx, by]) => tx(ps.X + f * (c * bx - s * by), ps.Y + f * (s * bx + c * by)).map((v) => v.toFixed(1)).join(","));
    svg.appendChild(el("polygon", {points: pts.join(" "), fill: "#ffb347", "fill-opacity": 0.5, stroke: "#8a4b00", "data-testid": "fish", id: "fish", cursor: "move"}));
    const [hx, hy] = tx(ps.X + f * 0.2 * c, ps.Y + f * 0.2 * s);
    svg.appendChild(el("circle", {cx: hx, cy: hy, r: 5, fill: "#fff", stroke: "#8a4b00", id: "heading", "data-testid": "heading", cursor: "grab"}));
    legend.push(["#ffb347", `the fish at rest at its start${f > 1 ? ` (drawn ${f.toFixed(1)}× its size)` : " (to scale)"}`]);
  } else if (S.answer && S.answer.plan) {
    const a = S.answer.plan, k0 = 0.25 * k, f = Math.max(1, FISH_MIN_PX / k0);
    const c = Math.cos(a.psi[0]), s = Math.sin(a.psi[0]);
    const pts = FISH.map(([bx, by]) => tx(a.X[0] + f * (c * bx - s * by), a.Y[0] + f * (s * bx + c * by)).map((v) => v.toFixed(1)).join(","));
    svg.appendChild(el("polygon", {points: pts.join(" "), fill: "none", stroke: "#888", "stroke-dasharray": "3 2", "data-testid": "fish-free"}));
    legend.push(["#bbb", `start: free, where the solver put the fish, already swimming${f > 1 ? ` (drawn ${f.toFixed(1)}× its size)` : " (to scale)"}`]);
  } else {
    legend.push(["#ffb347", "start: free (the solver places a swimming fish)"]);
  }
  // the answer: the closest path, the spans outside the tolerance, the largest deviation
  const a = S.answer && S.answer.plan;
  if (a) {
    const runup = S.answer.runup_s || 0;
    const pre = a.t.map((t) => t <= runup + 1e-9);
    polyline(svg, a.X.map((x, i) => pre[i] ? x : null), a.Y, tx, {stroke: "#7aa7e0", "stroke-width": 1.5, "stroke-dasharray": "2 2"});
    polyline(svg, a.X.map((x, i) => (pre[i] && a.t[i] < runup - 1e-9) ? null : x), a.Y, tx, {stroke: "#1f6fd1", "stroke-width": 2});
    legend.push(["#1f6fd1", S.answer.status === "feasible" ? "the plan" : "the closest path found"]);
    if (runup > 0) legend.push(["#7aa7e0", `run-up from rest (${runup} s)`, "2 2"]);
    let marked = false;
    for (const s of S.answer.outside_tolerance) {
      polyline(svg, a.X.map((x, i) => (a.t[i] >= s.t_start_s - 1e-9 && a.t[i] <= s.t_end_s + 1e-9) ? x : null), a.Y, tx,
               {stroke: "#d1452a", "stroke-width": 6, "stroke-opacity": 0.4, "stroke-linecap": "round"});
      marked = true;
    }
    if (marked) legend.push(["#d1452a", `outside the tolerance (${(S.answer.tolerance_m * 1000).toFixed(3).replace(/\.?0+$/, "")} mm)`]);
    const tm = S.answer.summary && S.answer.summary.time_of_max_deviation_s;
    if (tm != null) {
      let i = 0; a.t.forEach((t, j) => { if (Math.abs(t - tm) < Math.abs(a.t[i] - tm)) i = j; });
      if (a.X_desired[i] !== null) {
        const [p1x, p1y] = tx(a.X[i], a.Y[i]), [p2x, p2y] = tx(a.X_desired[i], a.Y_desired[i]);
        svg.appendChild(el("line", {x1: p1x, y1: p1y, x2: p2x, y2: p2y, stroke: "#a0007a", "stroke-width": 1.5}));
        svg.appendChild(el("circle", {cx: p1x, cy: p1y, r: 4, fill: "none", stroke: "#a0007a", "stroke-width": 1.5}));
        svg.appendChild(el("text", {x: p1x + 7, y: p1y - 6, "font-size": 11, fill: "#a0007a", stroke: "#fff",
                                    "stroke-width": 3, "paint-order": "stroke"},
                           `largest deviation ${(S.answer.max_deviation_m * 1000).toPrecision(2)} mm at t = ${tm.toFixed(2)} s`));
      }
    }
  }
  $("legend").innerHTML = legend.map(([c, t, dash]) => `<span><i style="border-top-color:${c};${dash ? "border-top-style:dashed" : ""}"></i>${esc(t)}</span>`).join("");
  renderTail();
}
function renderTail() {
  const svg = $("tail-plot"), W = +svg.getAttribute("width"), H = +svg.getAttribute("height");
  svg.replaceChildren();
  const a = S.answer && S.answer.plan;
  const st = (S.answer && S.answer.limits.stall_deg) || (S.preview && S.preview.stall_deg) || [-30, 30];
  const T = a ? a.t[a.t.length - 1] : (S.preview ? S.preview.horizon_s : 10);
  const lo = Math.min(st[0], -5) - 6, hi = Math.max(st[1], 5) + 6;
  const L = 44, R = 8, TOP = 20, B = 22;
  const tx = (t, th) => [L + (t / T) * (W - L - R), TOP + (hi - th) / (hi - lo) * (H - TOP - B)];
  const ts = niceStep(T, 10);
  for (let t = 0; t <= T + 1e-9; t += ts) {
    const [px] = tx(t, 0);
    svg.appendChild(el("line", {x1: px, x2: px, y1: TOP, y2: H - B, stroke: "#eef0f3"}));
    if (px < W - R - 40)                   // the last one would run into "t [s]"
      svg.appendChild(el("text", {x: px - 4, y: H - 8, "font-size": 10, fill: "#778"}, +t.toFixed(2)));
  }
  const hs = niceStep(hi - lo, 5);
  for (let v = Math.ceil(lo / hs) * hs; v <= hi; v += hs) {
    const [, py] = tx(0, v);
    svg.appendChild(el("line", {x1: L, x2: W - R, y1: py, y2: py, stroke: "#eef0f3"}));
    svg.appendChild(el("text", {x: 4, y: py + 3, "font-size": 10, fill: "#778"}, `${v}°`));
  }
  svg.appendChild(el("text", {x: W - R - 4, y: H - 8, "font-size": 10, fill: "#556", "text-anchor": "end"}, "t [s]"));
  if (a && S.answer.runup_s > 0) {
    const [r0] = tx(0, 0), [r1] = tx(S.answer.runup_s, 0);
    svg.appendChild(el("rect", {x: r0, y: TOP, width: r1 - r0, height: H - TOP - B, fill: "#eaf1fb"}));
    svg.appendChild(el("text", {x: r0 + 4, y: H - B - 4, "font-size": 10, fill: "#557"}, "run-up"));
  }
  for (const v of st) {
    const [, py] = tx(0, v);
    svg.appendChild(el("line", {x1: L, x2: W - R, y1: py, y2: py, stroke: "#d1452a", "stroke-dasharray": "6 4"}));
  }
  if (a) {
    polyline(svg, a.t, a.theta_deg, tx, {stroke: "#1f6fd1", "stroke-width": 1.4});
    const rate = S.answer.limits.max_rate_deg_s;
    svg.appendChild(el("text", {x: W - R - 4, y: 13, "font-size": 11, fill: "#1f6fd1", "text-anchor": "end"},
                       `θ(t) [deg], the tail's angle; dashed: the stall bounds ${+st[0].toFixed(2)}° and ${+st[1].toFixed(2)}°${rate ? `; servo speed limit ${+rate.toFixed(3)} deg/s` : ""}`));
  } else {
    svg.appendChild(el("text", {x: W / 2, y: H / 2, "font-size": 12, fill: "#99a", "text-anchor": "middle"}, "θ(t) appears here after Check or Solve"));
  }
}
function svgPoint(ev) {
  const svg = $("path-plot"), p = svg.createSVGPoint();
  p.x = ev.clientX; p.y = ev.clientY;
  const q = p.matrixTransform(svg.getScreenCTM().inverse());
  return S.inv(q.x, q.y);
}
function onDown(ev) {
  if (!S.doc) return;
  const id = ev.target.id;
  if (id === "fish" || id === "heading") { S.drag = id; $("path-plot").setPointerCapture(ev.pointerId); ev.preventDefault(); return; }
  if (!S.drawing) return;
  const [x, y] = svgPoint(ev), last = S.points[S.points.length - 1];
  if (last && Math.hypot(x - last[0], y - last[1]) < 1e-3) return;
  S.points.push([r4(x), r4(y)]);
  if (S.points.length === 2 && !S.poseSet && pose()) {     // the fish 0.1 m behind the start, facing along
    const [p0, p1] = S.points, h = Math.atan2(p1[1] - p0[1], p1[0] - p0[0]);
    setPose({X: p0[0] - 0.1 * Math.cos(h), Y: p0[1] - 0.1 * Math.sin(h), psi_deg: h * 180 / Math.PI});
  }
  drawnPath(); syncControls(); changed(false);
}
function onMove(ev) {
  if (!S.drag) return;
  const [x, y] = svgPoint(ev), p = pose();
  if (S.drag === "fish") setPose({X: x, Y: y, psi_deg: p.psi_deg});
  else setPose({X: p.X, Y: p.Y, psi_deg: Math.atan2(y - p.Y, x - p.X) * 180 / Math.PI});
  S.poseSet = true; syncControls(); render();
}
function onUp() { if (S.drag) { S.drag = null; changed(false); } }

// ----------------------------------------------------------------------------- start
async function start() {
  try { S.schema = await api("GET", "/api/schema"); limits(); } catch (e) { /* the server checks anyway */ }
  const list = await api("GET", "/api/problems");
  for (const n of list.problems) $("problem-select").appendChild(Object.assign(document.createElement("option"), {value: n, textContent: n}));
  $("problem-select").addEventListener("change", async () => {
    const n = $("problem-select").value; if (!n) return;
    try { const r = await api("GET", `/api/problems/${encodeURIComponent(n)}`); setDoc(r.document, r.file); }
    catch (e) { setVerdict("error", esc(e.message)); }
  });
  $("problem-file").addEventListener("change", async () => {
    const f = $("problem-file").files[0]; if (!f) return;
    try { const r = await api("POST", "/api/load", {yaml: await f.text(), file: f.name}); setDoc(r.document, r.file); $("problem-select").value = ""; }
    catch (e) { setVerdict("error", esc(e.message)); }
  });
  for (const id of ["name", "timing", "speed", "speed-max", "horizon", "tolerance", "start", "x0", "y0", "psi0", "law", "freq", "stall", "rate", "tank"])
    $(id).addEventListener("change", () => readControls(id));
  $("draw").addEventListener("click", () => {
    if (S.drawing) { S.drawing = false; syncControls(); render(); return; }
    S.drawing = true; S.drawn = true; S.points = []; S.poseSet = false;
    if (S.file) { S.doc.name = "drawn"; S.file = null; }
    delete S.doc.path; clearAnswer(); syncControls(); changed(false);
  });
  $("undo").addEventListener("click", () => { S.points.pop(); drawnPath(); syncControls(); changed(false); });
  $("clear").addEventListener("click", () => { S.points = []; if (S.drawn) delete S.doc.path; drawnPath(); syncControls(); changed(false); });
  $("check").addEventListener("click", () => submit("check"));
  $("solve").addEventListener("click", () => submit("solve"));
  $("cancel").addEventListener("click", cancel);
  $("download-yaml").addEventListener("click", downloadYaml);
  $("zoom-in").addEventListener("click", () => { if (S.view) { S.view.k *= 2; render(); } });
  $("zoom-out").addEventListener("click", () => { if (S.view) { S.view.k /= 2; render(); } });
  $("zoom-fit").addEventListener("click", () => { S.view = null; render(); });
  const svg = $("path-plot");
  svg.addEventListener("pointerdown", onDown);
  svg.addEventListener("pointermove", onMove);
  svg.addEventListener("pointerup", onUp);
  setDoc(defaultDoc(), null);
}
// for scripts and tests: the page's point (clientX, clientY) of a tank point [m]
window.planner = {
  toClient(x, y) {
    const svg = $("path-plot"), [px, py] = S.tx(x, y), p = svg.createSVGPoint();
    p.x = px; p.y = py;
    const q = p.matrixTransform(svg.getScreenCTM());
    return {x: q.x, y: q.y};
  },
  state: () => ({doc: S.doc, version: S.version, answerVersion: S.answerVersion, job: S.job}),
};
start();

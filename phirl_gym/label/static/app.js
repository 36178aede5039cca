// phirl label: the page. Plain JavaScript, no build step; talks to the server's /api routes.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { session: null, demo: null, info: null, t: 0, playing: null, curves: null, active: 0 };
const FPS = 20;

async function api(path, options) {
  const response = await fetch(path, options);
  const body = await response.json().catch(() => ({ detail: response.statusText }));
  if (!response.ok) throw new Error(typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail));
  return body;
}

function say(text, kind) {
  const box = $("message");
  box.textContent = text;
  box.className = kind || "";
}

function annotator() {
  return $("annotator").value.trim();
}

function renderDemoList() {
  const list = $("demo-list");
  list.replaceChildren();
  for (const row of state.session.demos) {
    const item = document.createElement("li");
    item.dataset.demo = row.demo;
    const done = row.labelled_by.length > 0;
    item.className = (done ? "done" : "todo") + (row.demo === state.demo ? " current" : "");
    const status = document.createElement("span");
    status.className = "state";
    status.textContent = done ? "done by " + row.labelled_by.join(", ") : "to do";
    item.append(row.demo, status);
    item.addEventListener("click", () => openDemo(row.demo));
    list.append(item);
  }
}

async function refreshSession() {
  state.session = await api("/api/session");
  renderDemoList();
}

function boundaryRows() {
  return Array.from(document.querySelectorAll("#boundaries .boundary"));
}

function renderBoundaries() {
  const box = $("boundaries");
  box.replaceChildren();
  const mine = state.info.labels[annotator()] || [];
  state.info.boundaries.forEach((b, k) => {
    const row = document.createElement("div");
    row.className = "boundary";
    row.dataset.k = k;
    const jump = document.createElement("button");
    jump.type = "button";
    jump.textContent = "step " + b;
    jump.title = "show this boundary's state";
    jump.addEventListener("click", () => focusBoundary(k));
    const slider = document.createElement("input");
    slider.type = "range";
    slider.min = 0;
    slider.max = 100;
    slider.className = "value-slider";
    slider.setAttribute("aria-label", "progress at step " + b);
    const number = document.createElement("input");
    number.type = "number";
    number.min = 0;
    number.max = 100;
    number.step = "any";
    number.className = "value-number";
    number.setAttribute("aria-label", "progress at step " + b);
    if (mine[k] !== undefined) number.value = slider.value = mine[k];
    else slider.value = 0;
    slider.addEventListener("input", () => { number.value = slider.value; drawTimeline(); });
    number.addEventListener("input", () => { if (number.value !== "") slider.value = number.value; drawTimeline(); });
    number.addEventListener("focus", () => focusBoundary(k, false));
    number.addEventListener("keydown", (event) => {
      if (event.key !== "Enter") return;
      event.preventDefault();
      const next = boundaryRows()[k + 1];
      if (next) next.querySelector(".value-number").focus();
      else $("save").focus();
    });
    row.append(jump, slider, number);
    box.append(row);
  });
}

function focusBoundary(k, moveFocus = true) {
  state.active = k;
  boundaryRows().forEach((row, i) => row.classList.toggle("active", i === k));
  seek(state.info.boundaries[k]);
  if (moveFocus) boundaryRows()[k].querySelector(".value-number").focus();
}

function seek(t) {
  if (!state.info) return;
  state.t = Math.max(0, Math.min(state.info.n_frames - 1, t));
  $("frame").src = `/api/demos/${encodeURIComponent(state.demo)}/frames/${state.t}`;
  $("scrub").value = state.t;
  $("frame-index").textContent = `${state.t} / ${state.info.n_frames - 1}`;
  drawTimeline();
}

function togglePlay() {
  if (state.playing) {
    clearInterval(state.playing);
    state.playing = null;
  } else {
    state.playing = setInterval(() => {
      if (!$("frame").complete) return; // wait for the frame being rendered
      if (state.t >= state.info.n_frames - 1) togglePlay();
      else seek(state.t + 1);
    }, 1000 / FPS);
  }
  $("play").textContent = state.playing ? "pause" : "play";
}

async function openDemo(demo) {
  if (state.playing) togglePlay();
  state.demo = demo;
  state.info = await api(`/api/demos/${encodeURIComponent(demo)}`);
  state.curves = state.session.has_run ? await api(`/api/demos/${encodeURIComponent(demo)}/curves`) : null;
  $("demo-name").textContent = demo;
  $("scrub").max = state.info.n_frames - 1;
  renderBoundaries();
  renderDemoList();
  say("");
  seek(0);
  if (document.activeElement instanceof HTMLElement) document.activeElement.blur(); // arrows step the new demo
}

function enteredValues() {
  return boundaryRows().map((row) => {
    const text = row.querySelector(".value-number").value.trim();
    return text === "" ? null : Number(text);
  });
}

async function saveAndNext() {
  try {
    const result = await api(`/api/demos/${encodeURIComponent(state.demo)}/labels`, {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ annotator: annotator(), values: enteredValues() }),
    });
    localStorage.setItem("phirl-annotator", annotator());
    await refreshSession();
    const next = state.session.demos.find((row) => !row.labelled_by.includes(annotator()));
    say(`saved ${result.demo} (${result.labelled_by.join(", ")})` + (next ? "" : "; every demo is labelled"), "ok");
    if (next) {
      await openDemo(next.demo);
      say(`saved ${result.demo}; now ${next.demo}`, "ok");
    }
  } catch (error) {
    say("not saved: " + error.message, "error");
  }
}

function scale(values) {
  const lo = Math.min(...values), hi = Math.max(...values);
  return values.map((v) => (hi > lo ? (100 * (v - lo)) / (hi - lo) : 50));
}

function drawTimeline() {
  const canvas = $("timeline");
  if (!state.info) return;
  canvas.width = canvas.clientWidth;
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height, n = Math.max(state.info.n_frames - 1, 1);
  const x = (t) => 6 + ((w - 12) * t) / n;
  const y = (p) => h - 6 - ((h - 12) * p) / 100;
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = "#bbb";
  state.info.boundaries.forEach((b) => { ctx.beginPath(); ctx.moveTo(x(b), 0); ctx.lineTo(x(b), h); ctx.stroke(); });
  if (state.curves) {
    [["potential", "#1f77b4"], ["cumulative_reward", "#ff7f0e"]].forEach(([key, color], i) => {
      const ys = scale(state.curves[key]);
      ctx.strokeStyle = color;
      ctx.beginPath();
      ys.forEach((p, t) => (t ? ctx.lineTo(x(t), y(p)) : ctx.moveTo(x(t), y(p))));
      ctx.stroke();
      ctx.fillStyle = color;
      ctx.fillText((key === "potential" ? "learned h" : "cumulative " + state.curves.reward + " reward") + ", scaled to its range", 10, 12 + 12 * i);
    });
  }
  for (const [name, values] of Object.entries(state.info.labels)) {
    if (name === annotator()) continue;
    ctx.fillStyle = "#aaa";
    values.forEach((p, k) => ctx.fillRect(x(state.info.boundaries[k]) - 2, y(p) - 2, 4, 4));
  }
  ctx.fillStyle = "#2a7a2a";
  enteredValues().forEach((p, k) => {
    if (p === null || !Number.isFinite(p)) return;
    ctx.beginPath();
    ctx.arc(x(state.info.boundaries[k]), y(Math.max(0, Math.min(100, p))), 4, 0, 2 * Math.PI);
    ctx.fill();
  });
  ctx.strokeStyle = "#d62728";
  ctx.beginPath();
  ctx.moveTo(x(state.t), 0);
  ctx.lineTo(x(state.t), h);
  ctx.stroke();
}

async function showAgreement() {
  const box = $("agreement");
  box.hidden = !box.hidden;
  if (box.hidden) return;
  const rows = await api("/api/agreement");
  const body = $("agreement-rows");
  body.replaceChildren();
  if (!rows.length) body.innerHTML = "<tr><td colspan=4>no demo has two annotators yet</td></tr>";
  for (const row of rows) {
    const tr = document.createElement("tr");
    [row.demo, row.annotators.join(", "), row.mean, row.per_boundary.join("  ")].forEach((text) => {
      const td = document.createElement("td");
      td.textContent = text;
      tr.append(td);
    });
    body.append(tr);
  }
}

function onKey(event) {
  if (!state.info) return;
  // a focused field or button keeps its own keys (the scrub bar steps by itself, a slider sets its value)
  if (event.target.closest && event.target.closest("input, button, textarea, select")) return;
  const step = event.shiftKey ? 10 : 1;
  const bounds = state.info.boundaries;
  if (event.key === "ArrowRight") seek(state.t + step);
  else if (event.key === "ArrowLeft") seek(state.t - step);
  else if (event.key === "Home") seek(0);
  else if (event.key === "End") seek(state.info.n_frames - 1);
  else if (event.key === "PageDown") { const b = bounds.find((v) => v > state.t); if (b !== undefined) seek(b); }
  else if (event.key === "PageUp") { const b = [...bounds].reverse().find((v) => v < state.t); if (b !== undefined) seek(b); }
  else if (event.key === " ") togglePlay();
  else return;
  event.preventDefault();
}

async function start() {
  await refreshSession();
  $("dataset").textContent = `${state.session.dataset} → ${state.session.out}`;
  $("view-caption").textContent = state.session.caption;
  $("annotator").value = new URLSearchParams(location.search).get("annotator")
    || localStorage.getItem("phirl-annotator") || state.session.annotator;
  $("annotator").addEventListener("change", () => state.info && (renderBoundaries(), drawTimeline()));
  $("play").addEventListener("click", togglePlay);
  $("scrub").addEventListener("input", () => seek(Number($("scrub").value)));
  $("save").addEventListener("click", saveAndNext);
  $("agreement-toggle").addEventListener("click", showAgreement);
  $("frame").addEventListener("error", () => {
    api($("frame").src).catch((error) => say("frame not shown: " + error.message, "error"));
  });
  $("timeline").addEventListener("click", (event) => {
    const rect = event.target.getBoundingClientRect();
    seek(Math.round(((event.clientX - rect.left - 6) / (rect.width - 12)) * (state.info.n_frames - 1)));
  });
  document.addEventListener("keydown", onKey);
  window.addEventListener("resize", drawTimeline);
  const first = state.session.demos.find((row) => !row.labelled_by.includes(annotator())) || state.session.demos[0];
  if (first) await openDemo(first.demo);
}

start().catch((error) => say("could not start: " + error.message, "error"));

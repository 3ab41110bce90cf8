// The installer's page: built from /api/info, updated from /events (server-sent events).
"use strict";

const $ = (id) => document.getElementById(id);
const series = new Map(); // "block/name" -> {t: [], v: [], canvas}
let info = null;
let historySeconds = 600;

function el(tag, attrs = {}, text = "") {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text) node.textContent = text;
  return node;
}

function fmt(v) {
  if (v === null || v === undefined) return "--";
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
  return String(v);
}

// A browser opens at most 6 connections to one host: the first devices stream, the rest refresh.
const STREAMED = 4;

function refresh(img, name) {
  img.src = `/snapshot/${encodeURIComponent(name)}?t=${Date.now()}`;
}

function buildViews() {
  const views = $("views");
  info.devices.forEach((device, index) => {
    const figure = el("figure", {id: `view-${device.name}`, class: device.kind === "stereo" ? "stereo" : ""});
    const img = el("img", {alt: `live view of ${device.name}`});
    if (index < STREAMED) {
      img.src = `/stream/${encodeURIComponent(device.name)}`;
    } else {
      img.addEventListener("load", () => setTimeout(() => refresh(img, device.name), 500));
      img.addEventListener("error", () => setTimeout(() => refresh(img, device.name), 2000));
      refresh(img, device.name);
    }
    const caption = el("figcaption");
    caption.append(el("b", {}, device.name), ` ${device.kind}: `, el("span", {id: `device-${device.name}`}, "--"));
    if (device.readers.length) caption.append(" | " + device.readers.join(", "));
    figure.append(img, caption);
    views.append(figure);
  });
}

function buildTable() {
  const rows = $("estimator-rows");
  for (const est of info.estimators) {
    const row = el("tr", {id: `est-${est.name}`});
    row.append(el("td", {}, est.name), el("td", {}, est.type), el("td", {class: "status"}, "--"),
               el("td", {class: "quality"}, "--"), el("td", {class: "values"}, ""));
    rows.append(row);
  }
}

function buildCharts() {
  const charts = $("charts");
  for (const key of info.plots) {
    const figure = el("figure");
    const canvas = el("canvas", {width: "300", height: "90", id: `chart-${key}`});
    figure.append(canvas, el("figcaption", {}, key));
    charts.append(figure);
    series.set(key, {t: [], v: [], canvas});
  }
}

function drawChart(entry) {
  const ctx = entry.canvas.getContext("2d");
  const w = entry.canvas.width, h = entry.canvas.height;
  ctx.clearRect(0, 0, w, h);
  const pts = entry.v.map((v, i) => [entry.t[i], v]).filter((p) => p[1] !== null);
  if (pts.length < 2) return;
  const t1 = entry.t[entry.t.length - 1], t0 = t1 - historySeconds;
  let lo = Math.min(...pts.map((p) => p[1])), hi = Math.max(...pts.map((p) => p[1]));
  if (hi - lo < 1e-9) { hi += 0.5; lo -= 0.5; }
  ctx.strokeStyle = "#fc6"; ctx.lineWidth = 1.5; ctx.beginPath();
  pts.forEach(([t, v], i) => {
    const x = ((t - t0) / historySeconds) * w, y = h - 12 - ((v - lo) / (hi - lo)) * (h - 24);
    if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke();
  ctx.fillStyle = "#aaa"; ctx.font = "10px sans-serif";
  ctx.fillText(fmt(hi), 2, 10); ctx.fillText(fmt(lo), 2, h - 2);
  ctx.fillText(`now ${fmt(pts[pts.length - 1][1])}`, w - 80, 10);
}

function addPoint(key, t, v) {
  const entry = series.get(key);
  if (!entry) return;
  entry.t.push(t); entry.v.push(v);
  while (entry.t.length && entry.t[0] < t - historySeconds) { entry.t.shift(); entry.v.shift(); }
}

function show(report) {
  const s = report.system;
  const state = $("state");
  state.textContent = s.appliance_state;
  state.className = `badge ${s.appliance_state}`;
  $("loop").textContent = `loop ${fmt(s.loop_rate)}/${fmt(s.target_rate)} Hz, p99 ${fmt(s.p99_tick)} ms, ` +
    `worst ${fmt(s.worst_tick)} ms, overruns ${fmt(s.overruns)}`;
  const faults = $("faults");
  faults.textContent = s.faults.length ? `faults latched: ${s.faults.join(", ")}` : "faults latched: none";
  faults.className = s.faults.length ? "latched" : "";
  for (const [name, st] of Object.entries(s.devices || {})) {
    const span = $(`device-${name}`);
    if (span) {
      span.textContent = st;
      span.className = st === "ok" ? "state-ok" : st === "starting" ? "state-starting" : "state-bad";
    }
  }
  for (const [name, e] of Object.entries(report.estimators)) {
    const row = $(`est-${name}`);
    if (!row) continue;
    row.querySelector(".status").textContent = e.status;
    row.querySelector(".quality").textContent = fmt(e.quality);
    const shown = Object.entries(e.values).slice(0, 6).map(([k, v]) => `${k}=${fmt(v)}`);
    row.querySelector(".values").textContent = shown.join("  ");
  }
}

function onEvent(message) {
  const data = JSON.parse(message.data);
  show(data.status);
  for (const [key, v] of Object.entries(data.plot)) addPoint(key, data.t, v);
  for (const entry of series.values()) drawChart(entry);
}

async function loadText(id, url) {
  const target = $(id);
  if (!target.textContent) target.textContent = await (await fetch(url)).text();
}

async function start() {
  info = await (await fetch("/api/info")).json();
  historySeconds = info.history_s;
  $("site").textContent = info.site;
  document.title = `fieldsense ${info.site}`;
  buildViews(); buildTable(); buildCharts();
  const events = new EventSource("/events");
  events.onmessage = onEvent;
  events.onerror = () => { $("state").textContent = "offline"; $("state").className = "badge offline"; };
  const history = await (await fetch("/api/history")).json();
  for (const [key, values] of Object.entries(history.series)) {
    values.forEach((v, i) => addPoint(key, history.t[i], v));
  }
  $("registers-details").addEventListener("toggle", () => loadText("register-map", "/api/registers"));
  $("config-details").addEventListener("toggle", () => loadText("resolved-config", "/api/config"));
}

start();

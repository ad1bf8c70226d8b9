// The review page's timeline: one canvas with a time axis and one row per track, the cursor across
// all of them, a zoomable and scrollable view. Tracks give items as spans {a, b, label, color} or
// ticks {t, label, color}, or a line of samples {t, v}; only what falls in the view is drawn.
import { lowerBound } from "/static/review-data.js";

const GUTTER = 150;  // px: the track names
const AXIS = 22;
const ROW = 22;
const MIN_SPAN_NS = 2e9;  // the closest zoom: two seconds across

export function formatTime(ns) {
  const sign = ns < 0 ? "-" : "";
  let ms = Math.round(Math.abs(ns) / 1e6);
  const h = Math.floor(ms / 3600000); ms -= h * 3600000;
  const m = Math.floor(ms / 60000); ms -= m * 60000;
  const s = Math.floor(ms / 1000); ms -= s * 1000;
  const mm = h ? String(m).padStart(2, "0") : String(m);
  return `${sign}${h ? `${h}:` : ""}${mm}:${String(s).padStart(2, "0")}.${String(ms).padStart(3, "0")}`;
}

export function formatSpan(ns) {
  const s = ns / 1e9;
  if (s < 90) return `${s.toFixed(s < 10 ? 1 : 0)} s`;
  if (s < 5400) return `${(s / 60).toFixed(1)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

const STEPS_S = [0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300, 600, 900, 1800, 3600];

export class Timeline {
  constructor(canvas, { start, end, onSeek, onSelect, onView }) {
    this.canvas = canvas; this.start = start; this.end = end;
    this.onSeek = onSeek; this.onSelect = onSelect; this.onView = onView;
    this.tracks = []; this.cursor = start; this.marks = {}; this.selected = null;
    this._wire();
    // Opens on the whole block as the fit button shows it, the widest view zooming out gives: zooming
    // in and out again comes back here (an unpadded start did not when zooming in stopped at the
    // closest zoom). Quietly: the page asks for its first events itself, not for the whole block.
    this.fit({ notify: false });
  }

  get span() { return this.viewEnd - this.viewStart; }

  setTracks(tracks) { this.tracks = tracks; }

  xOf(t) { return GUTTER + ((t - this.viewStart) / this.span) * (this.width - GUTTER); }

  tOf(x) { return this.viewStart + ((x - GUTTER) / (this.width - GUTTER)) * this.span; }

  setView(a, b, { notify = true } = {}) {
    const full = Math.max(this.end - this.start, MIN_SPAN_NS);
    let span = Math.min(Math.max(b - a, MIN_SPAN_NS), full * 1.02);
    const pad = full * 0.01;
    a = Math.max(this.start - pad, Math.min(a, this.end + pad - span));
    span = Math.min(span, this.end + pad - a);
    this.viewStart = a; this.viewEnd = a + span;
    if (notify) this.onView(this);
  }

  zoom(factor, anchor = this.cursor) {
    const span = this.span / factor;
    const frac = (anchor - this.viewStart) / this.span;
    const f = Number.isFinite(frac) && frac >= 0 && frac <= 1 ? frac : 0.5;
    this.setView(anchor - f * span, anchor - f * span + span);
  }

  fit(options) { const pad = (this.end - this.start) * 0.01; this.setView(this.start - pad, this.end + pad, options); }

  scroll(fraction) { this.setView(this.viewStart + fraction * this.span, this.viewEnd + fraction * this.span); }

  // Keep the cursor in view while playing or stepping: page the view on when it leaves.
  follow(t) {
    if (t < this.viewStart || t > this.viewEnd) {
      const span = this.span;
      this.setView(t - span * 0.1, t + span * 0.9);
    }
  }

  _wire() {
    const c = this.canvas;
    let dragging = false;
    const point = (e) => { const r = c.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; };
    c.addEventListener("pointerdown", (e) => {
      const [x, y] = point(e);
      if (x < GUTTER) return;
      const hit = this.hit(x, y);
      if (hit && hit.item.selectable) { this.onSelect(hit.item); return; }
      dragging = true;
      c.setPointerCapture(e.pointerId);
      this.onSeek(this.tOf(x), { urgent: true });
    });
    c.addEventListener("pointermove", (e) => {
      if (!dragging) return;
      const [x] = point(e);
      this.onSeek(Math.max(this.start, Math.min(this.end, this.tOf(Math.max(GUTTER, x)))), { urgent: true });
    });
    const stop = () => { dragging = false; };
    c.addEventListener("pointerup", stop);
    c.addEventListener("pointercancel", stop);
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const [x] = point(e);
      if (e.shiftKey || Math.abs(e.deltaX) > Math.abs(e.deltaY)) {
        this.scroll(((e.shiftKey ? e.deltaY : e.deltaX) || e.deltaY) / 1000);
      } else {
        this.zoom(e.deltaY < 0 ? 1.25 : 0.8, x >= GUTTER ? this.tOf(x) : this.cursor);
      }
    }, { passive: false });
  }

  // The item under a point (for selecting a segment), or null.
  hit(x, y) {
    const row = Math.floor((y - AXIS) / ROW);
    const track = this.tracks[row];
    if (!track || !track.spans) return null;
    const t = this.tOf(x), slack = (4 / (this.width - GUTTER)) * this.span;
    const item = track.spans.find((s) => s.a - slack <= t && t <= s.b + slack);
    return item ? { track, item } : null;
  }

  draw() {
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const width = c.clientWidth || 800;
    const height = AXIS + this.tracks.length * ROW + 4;
    if (c.width !== Math.round(width * dpr) || c.height !== Math.round(height * dpr)) {
      c.width = Math.round(width * dpr); c.height = Math.round(height * dpr);
      c.style.height = `${height}px`;  // CSSOM, not an inline style attribute: the CSP allows it
    }
    this.width = width;
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, width, height);
    ctx.font = "12px system-ui, sans-serif";
    ctx.textBaseline = "middle";
    this._axis(ctx, width, height);
    this.tracks.forEach((track, i) => this._track(ctx, track, AXIS + i * ROW, width));
    this._marks(ctx, height);
    const x = this.xOf(this.cursor);
    if (x >= GUTTER && x <= width) {
      ctx.strokeStyle = "#d92d20"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, height); ctx.stroke();
    }
  }

  _axis(ctx, width, height) {
    ctx.fillStyle = "#f2f4f7"; ctx.fillRect(0, 0, width, AXIS);
    const pxPerS = (width - GUTTER) / (this.span / 1e9);
    const step = STEPS_S.find((s) => s * pxPerS >= 70) || 3600;
    const first = Math.ceil((this.viewStart - this.start) / 1e9 / step) * step;
    ctx.fillStyle = "#475467"; ctx.strokeStyle = "#e4e7ec"; ctx.lineWidth = 1;
    for (let s = first; this.start + s * 1e9 <= this.viewEnd; s += step) {
      const x = this.xOf(this.start + s * 1e9);
      ctx.beginPath(); ctx.moveTo(x, AXIS - 6); ctx.lineTo(x, height); ctx.stroke();
      ctx.fillText(formatTime(s * 1e9).replace(/\.?0+$/, ""), x + 3, AXIS / 2);
    }
    // Where the view lies in the whole block: a thin bar along the top (zoomed in on a long block).
    if (this.viewStart > this.start || this.viewEnd < this.end) {
      const whole = this.end - this.start, w = width - GUTTER;
      const a = GUTTER + (Math.max(0, this.viewStart - this.start) / whole) * w;
      const b = GUTTER + (Math.min(whole, this.viewEnd - this.start) / whole) * w;
      ctx.fillStyle = "#d0d5dd"; ctx.fillRect(GUTTER, 0, w, 3);
      ctx.fillStyle = "#2457c5"; ctx.fillRect(a, 0, Math.max(3, b - a), 3);
      ctx.fillStyle = "#475467";
    }
    // Outside the block: shaded.
    ctx.fillStyle = "rgba(16, 24, 40, 0.06)";
    const x0 = this.xOf(this.start), x1 = this.xOf(this.end);
    if (x0 > GUTTER) ctx.fillRect(GUTTER, AXIS, x0 - GUTTER, height - AXIS);
    if (x1 < width) ctx.fillRect(x1, AXIS, width - x1, height - AXIS);
  }

  _track(ctx, track, top, width) {
    ctx.fillStyle = track.mine ? "#eef4ff" : (this.tracks.indexOf(track) % 2 ? "#fff" : "#f9fafb");
    ctx.fillRect(0, top, width, ROW);
    ctx.fillStyle = "#344054";
    ctx.save();
    ctx.beginPath(); ctx.rect(0, top, GUTTER - 6, ROW); ctx.clip();
    ctx.fillText(track.label, 6, top + ROW / 2);
    ctx.restore();
    ctx.save();
    ctx.beginPath(); ctx.rect(GUTTER, top, width - GUTTER, ROW); ctx.clip();
    if (track.line) this._line(ctx, track.line, top);
    if (track.spans) this._spans(ctx, track.spans, top);
    if (track.ticks) this._ticks(ctx, track.ticks, top);
    ctx.restore();
  }

  _spans(ctx, spans, top) {
    for (const s of spans) {
      if (s.b < this.viewStart || s.a > this.viewEnd) continue;
      const x0 = Math.max(GUTTER - 2, this.xOf(s.a)), x1 = Math.min(this.width + 2, this.xOf(s.b));
      const w = Math.max(2, x1 - x0);
      ctx.fillStyle = s.color || "#84adff";
      ctx.fillRect(x0, top + 3, w, ROW - 6);
      if (this.selected !== null && s.id === this.selected) {
        ctx.strokeStyle = "#101828"; ctx.lineWidth = 2; ctx.strokeRect(x0 + 1, top + 2, w - 2, ROW - 4);
      }
      if (w > 30 && s.label) {
        ctx.fillStyle = s.textColor || "#101828";
        ctx.save(); ctx.beginPath(); ctx.rect(x0, top, w, ROW); ctx.clip();
        ctx.fillText(s.label, x0 + 3, top + ROW / 2);
        ctx.restore();
      }
    }
  }

  _ticks(ctx, ticks, top) {
    let from = lowerBound(ticks, this.viewStart, (k) => k.t);
    let lastX = -Infinity;
    for (; from < ticks.length && ticks[from].t <= this.viewEnd; from += 1) {
      const k = ticks[from];
      const x = Math.round(this.xOf(k.t));
      if (x === lastX) continue;  // many events on one pixel: draw it once
      lastX = x;
      ctx.fillStyle = k.color || "#475467";
      ctx.fillRect(x - 1, top + 3, 3, ROW - 6);
      // The label, cut where the next tick starts (it names that one).
      let next = from + 1;
      while (next < ticks.length && Math.round(this.xOf(ticks[next].t)) === x) next += 1;
      const room = (next < ticks.length ? this.xOf(ticks[next].t) - 3 : this.width) - (x + 4);
      if (k.label && room > 14) {
        ctx.save(); ctx.beginPath(); ctx.rect(x + 3, top, room, ROW); ctx.clip();
        ctx.fillStyle = "#344054";
        ctx.fillText(k.label, x + 4, top + ROW / 2);
        ctx.restore();
      }
    }
  }

  _line(ctx, { points, min, max }, top) {
    if (!points.length) return;
    const y = (v) => top + ROW - 3 - ((v - min) / (max - min || 1)) * (ROW - 6);
    ctx.strokeStyle = "#2457c5"; ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.moveTo(GUTTER, y(points[0].v));
    for (const p of points) ctx.lineTo(this.xOf(p.t), y(p.v));
    ctx.lineTo(this.width, y(points[points.length - 1].v));
    ctx.stroke();
  }

  _marks(ctx, height) {
    const { onset, offset } = this.marks;
    ctx.setLineDash([4, 3]); ctx.lineWidth = 2; ctx.strokeStyle = "#7a2e0e";
    for (const t of [onset, offset]) {
      if (t === undefined || t === null) continue;
      const x = this.xOf(t);
      ctx.beginPath(); ctx.moveTo(x, AXIS); ctx.lineTo(x, height); ctx.stroke();
    }
    ctx.setLineDash([]);
    if (onset !== undefined && onset !== null && offset !== undefined && offset !== null) {
      ctx.fillStyle = "rgba(247, 144, 9, 0.15)";
      ctx.fillRect(this.xOf(onset), AXIS, this.xOf(offset) - this.xOf(onset), height - AXIS);
    }
  }
}

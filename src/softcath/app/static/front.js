// Front view of the workspace (paper, Fig. 21 and 25): the region the inverse
// kinematics can reach (and the projected hexagon spanned by A_i e_i), the square
// the thumb-stick covers, the target, the point reached after clamping onto that
// region, and the tip's projection.
// Seen along +z (from the base toward the tip): x to the right, y up.

import { MUSCLE_COLORS } from "./view3d.js";
import { PlaceWatch, steadyClick } from "./place.js";

export class FrontView {
  constructor(canvas, onTarget, onRefused) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.workspace = null;
    this.design = null;
    this.state = null;
    this.trail = [];
    this.onTarget = onTarget;
    // A click while the view moves on the page (place.js) sets nothing: `onRefused`.
    this.place = new PlaceWatch(canvas);
    steadyClick(canvas, this.place, e => {
      if (!this.onTarget) return;
      const r = canvas.getBoundingClientRect();
      const dpr = window.devicePixelRatio || 1;
      const px = (e.clientX - r.left) * dpr, py = (e.clientY - r.top) * dpr;
      const [x, y] = this.unproject(px, py);
      this.onTarget(x, y, e);
    }, e => { if (this.onTarget && onRefused) onRefused(e); });
  }

  setWorkspace(ws) { this.workspace = ws; }
  setDesign(d) { this.design = d; }
  setState(st) {
    this.state = st;
    if (st.tip_mm && st.tip_mm[0] !== null) {
      this.trail.push([st.tip_mm[0], st.tip_mm[1]]);
      if (this.trail.length > 240) this.trail.shift();
    }
  }

  // Half-width of the drawn square (mm): the stick's reach, or the design length.
  extent() {
    if (this.workspace) return this.workspace.stick_mm_per_unit * this.workspace.stick_full_scale * 1.08;
    return (this.design ? this.design.backbone_length_mm : 45) * 0.6;
  }

  project(x, y) {
    const w = this.canvas.width, h = this.canvas.height;
    const s = Math.min(w, h) / (2 * this.extent());
    return [w / 2 + x * s, h / 2 - y * s];
  }

  unproject(px, py) {
    const w = this.canvas.width, h = this.canvas.height;
    const s = Math.min(w, h) / (2 * this.extent());
    return [(px - w / 2) / s, (h / 2 - py) / s];
  }

  draw() {
    this.place.tick();
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const W = Math.max(1, Math.round(c.clientWidth * dpr)), H = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== W || c.height !== H) { c.width = W; c.height = H; }
    const ctx = this.ctx;
    ctx.clearRect(0, 0, W, H);
    ctx.lineWidth = 1 * dpr;
    // Axes through the un-actuated tip position.
    ctx.strokeStyle = "#243140";
    ctx.beginPath();
    let a = this.project(-this.extent(), 0), b = this.project(this.extent(), 0);
    ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]);
    a = this.project(0, -this.extent()); b = this.project(0, this.extent());
    ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]);
    ctx.stroke();

    const ws = this.workspace;
    if (ws) {
      // The thumb-stick square: +-512 units times the paper's scale (section 5.2).
      const r = ws.stick_mm_per_unit * ws.stick_full_scale;
      ctx.setLineDash([4 * dpr, 4 * dpr]);
      ctx.strokeStyle = "#3a4a5c";
      const p0 = this.project(-r, r), p1 = this.project(r, -r);
      ctx.strokeRect(p0[0], p0[1], p1[0] - p0[0], p1[1] - p0[1]);
      ctx.setLineDash([]);
      // The reachable region: the edge the inverse kinematics clamps a target onto
      // (outline_mm, one muscle at the maximum), so a clamped point lands on the line
      // drawn. The A_i e_i hexagon of Fig. 21 joins its corners straight: dashed.
      const path = pts => {
        ctx.beginPath();
        pts.forEach((v, i) => { const p = this.project(v[0], v[1]); i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1]); });
        ctx.closePath();
      };
      path(ws.outline_mm || ws.vertices_mm);
      ctx.fillStyle = "rgba(62,142,247,0.08)";
      ctx.fill();
      ctx.strokeStyle = "#5f7896";
      ctx.lineWidth = 1.5 * dpr;
      ctx.stroke();
      if (ws.outline_mm) {
        path(ws.vertices_mm);
        ctx.setLineDash([3 * dpr, 3 * dpr]);
        ctx.strokeStyle = "#3d4f64";
        ctx.lineWidth = 1 * dpr;
        ctx.stroke();
        ctx.setLineDash([]);
      }
      // A_i e_i for each muscle, in its colour.
      const names = (this.design && this.design.muscles) || ["R", "G", "B"];
      ws.reach_mm.forEach((A, i) => {
        const ang = ws.directions_deg[i] * Math.PI / 180;
        const o = this.project(0, 0), e = this.project(A * Math.cos(ang), A * Math.sin(ang));
        ctx.strokeStyle = MUSCLE_COLORS[names[i]];
        ctx.lineWidth = 2 * dpr;
        ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(e[0], e[1]); ctx.stroke();
        ctx.fillStyle = MUSCLE_COLORS[names[i]];
        ctx.font = `bold ${11 * dpr}px system-ui, sans-serif`;
        const l = this.project(1.12 * A * Math.cos(ang), 1.12 * A * Math.sin(ang));
        ctx.fillText(names[i], l[0] - 4 * dpr, l[1] + 4 * dpr);
      });
    } else {
      ctx.fillStyle = "#8c9aab";
      ctx.font = `${11 * dpr}px system-ui, sans-serif`;
      ctx.fillText("workspace not available", 8 * dpr, 16 * dpr);
    }

    // Scale bar: 10 mm.
    const sb0 = this.project(-this.extent() * 0.92, -this.extent() * 0.92);
    const sb1 = this.project(-this.extent() * 0.92 + 10, -this.extent() * 0.92);
    ctx.strokeStyle = "#8c9aab"; ctx.lineWidth = 2 * dpr;
    ctx.beginPath(); ctx.moveTo(sb0[0], sb0[1]); ctx.lineTo(sb1[0], sb1[1]); ctx.stroke();
    ctx.fillStyle = "#8c9aab"; ctx.font = `${10 * dpr}px system-ui, sans-serif`;
    ctx.fillText("10 mm", sb0[0], sb0[1] - 4 * dpr);

    const st = this.state;
    if (!st) return;
    if (this.trail.length > 1) {
      ctx.strokeStyle = "rgba(143,211,255,0.35)"; ctx.lineWidth = 1.5 * dpr;
      ctx.beginPath();
      this.trail.forEach((t, i) => { const p = this.project(t[0], t[1]); i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1]); });
      ctx.stroke();
    }
    if (st.target_mm && st.target_mm[0] !== null) {
      const p = this.project(st.target_mm[0], st.target_mm[1]);
      ctx.strokeStyle = "#f5b342"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath();
      ctx.moveTo(p[0] - 6 * dpr, p[1] - 6 * dpr); ctx.lineTo(p[0] + 6 * dpr, p[1] + 6 * dpr);
      ctx.moveTo(p[0] + 6 * dpr, p[1] - 6 * dpr); ctx.lineTo(p[0] - 6 * dpr, p[1] + 6 * dpr);
      ctx.stroke();
      if (st.reached_mm && st.reached_mm[0] !== null && st.clamped) {
        const q = this.project(st.reached_mm[0], st.reached_mm[1]);
        ctx.setLineDash([3 * dpr, 3 * dpr]); ctx.strokeStyle = "#f5b342"; ctx.lineWidth = 1 * dpr;
        ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
        ctx.setLineDash([]);
      }
    }
    if (st.reached_mm && st.reached_mm[0] !== null) {
      const q = this.project(st.reached_mm[0], st.reached_mm[1]);
      ctx.fillStyle = "#fff";
      ctx.beginPath(); ctx.arc(q[0], q[1], 3.5 * dpr, 0, 2 * Math.PI); ctx.fill();
    }
    const pr = st.predicted_tip_mm;
    if (pr && pr[0] !== null) {
      const q = this.project(pr[0], pr[1]);
      ctx.setLineDash([2 * dpr, 2 * dpr]); ctx.strokeStyle = "#8fd3ff"; ctx.lineWidth = 1 * dpr;
      ctx.beginPath(); ctx.arc(q[0], q[1], 8 * dpr, 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]);
    }
    const ms = st.measured_tip_mm;
    if (ms && ms[0] !== null) {
      // Where the endoscope camera sees the tip (closed loop): a green diamond.
      const q = this.project(ms[0], ms[1]), d = 5 * dpr;
      ctx.fillStyle = "#7be0a5";
      ctx.beginPath();
      ctx.moveTo(q[0], q[1] - d); ctx.lineTo(q[0] + d, q[1]); ctx.lineTo(q[0], q[1] + d); ctx.lineTo(q[0] - d, q[1]);
      ctx.closePath(); ctx.fill();
    }
    if (st.tip_mm && st.tip_mm[0] !== null) {
      const t = this.project(st.tip_mm[0], st.tip_mm[1]);
      ctx.strokeStyle = "#8fd3ff"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath(); ctx.arc(t[0], t[1], 6 * dpr, 0, 2 * Math.PI); ctx.stroke();
    }
  }
}

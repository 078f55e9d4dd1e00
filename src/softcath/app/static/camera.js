// The endoscope camera's image (softcath teleop --closed-loop): the view from the
// base along the axis, as the camera sees it (x to the right, y downward), with
// the target (amber +) and the tip mark the tracker found (ring) drawn on it.
// A click sets a target where the click is: the page sends the image pixel, the
// server turns it into the front-view point seen there at the model's tip height.
// A click while the image moves on the page (place.js) sets nothing: `onRefused`.

import { PlaceWatch, steadyClick } from "./place.js";

export class CameraView {
  constructor(canvas, onClick, onRefused) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.bitmap = null;
    this.meta = null;
    this.size = [320, 320];
    this.place = new PlaceWatch(canvas);
    steadyClick(canvas, this.place, e => {
      const [u, v] = this.toImage(e.clientX, e.clientY);
      if (u >= 0 && v >= 0 && u <= this.size[0] && v <= this.size[1]) onClick(u, v, e);
    }, onRefused);
  }

  setConfig(camera) { if (camera) this.size = camera.image_size_px; }

  setImage(bitmap, meta) {
    if (this.bitmap && this.bitmap.close) this.bitmap.close();
    this.bitmap = bitmap;
    this.meta = meta;
    if (meta && meta.image_size_px) this.size = meta.image_size_px;
  }

  // Image pixel (u right, v down) under a point of the page.
  toImage(clientX, clientY) {
    const r = this.canvas.getBoundingClientRect();
    return [(clientX - r.left) * this.size[0] / r.width, (clientY - r.top) * this.size[1] / r.height];
  }

  draw(servo) {
    this.place.tick();
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const W = Math.max(1, Math.round(c.clientWidth * dpr)), H = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== W || c.height !== H) { c.width = W; c.height = H; }
    const ctx = this.ctx;
    ctx.fillStyle = "#0c1117";
    ctx.fillRect(0, 0, W, H);
    const sx = W / this.size[0], sy = H / this.size[1];
    if (this.bitmap) ctx.drawImage(this.bitmap, 0, 0, W, H);
    else {
      ctx.fillStyle = "#8c9aab";
      ctx.font = `${11 * dpr}px system-ui, sans-serif`;
      ctx.fillText("waiting for the camera…", 8 * dpr, 16 * dpr);
    }
    const m = this.meta;
    if (m && m.target_px) {
      const [x, y] = [m.target_px[0] * sx, m.target_px[1] * sy];
      ctx.strokeStyle = "#f5b342"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath();
      ctx.moveTo(x - 8 * dpr, y); ctx.lineTo(x + 8 * dpr, y);
      ctx.moveTo(x, y - 8 * dpr); ctx.lineTo(x, y + 8 * dpr);
      ctx.stroke();
    }
    if (m && m.marker_px) {
      ctx.strokeStyle = "#8fd3ff"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath(); ctx.arc(m.marker_px[0] * sx, m.marker_px[1] * sy, 7 * dpr, 0, 2 * Math.PI); ctx.stroke();
    } else if (this.bitmap) {
      ctx.fillStyle = "#ffc9cb";
      ctx.font = `bold ${11 * dpr}px system-ui, sans-serif`;
      ctx.fillText("tip mark not seen", 8 * dpr, H - 10 * dpr);
    }
    // Which way is which: the camera's own image axes.
    ctx.fillStyle = "#8c9aab";
    ctx.font = `${10 * dpr}px system-ui, sans-serif`;
    ctx.fillText("+x →   +y ↓", W - 70 * dpr, 14 * dpr);
    if (servo && servo.closed_loop) {
      ctx.fillStyle = servo.tracking === "lost" ? "#ffc9cb" : "#b7f0cf";
      ctx.fillText(servo.tracking === "lost" ? "CLOSED LOOP · LOST" : "CLOSED LOOP", 8 * dpr, 14 * dpr);
    }
  }
}

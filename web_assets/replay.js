// Looking back at a run: a time slider over its stored steps (an ended run, or a live one
// while it is not running), play / pause at a chosen speed, a way back to the newest state,
// and a fork at the step shown. Each position is a frame the server replays from the store
// (GET /runs/{id}/frame): the console draws it instead of the newest state; the run itself
// never changes. The 3D view follows: each frame shown is sent to it (PUT /view {run_id,
// step, epoch}; at most one request in flight, the newest wins), and leaving the replay
// sends it back to the live run (PUT /view {run_id}).
import { api } from "./api.js";
import { $, say, setText } from "./dom.js";

export const SPEEDS = [0.25, 1, 4, 16, 64];  // simulated s per wall s while playing

// What the 3D view should show, sent to it as PUT /view bodies: one request in flight at a
// time; a body asked meanwhile waits, replaced by any newer one (scrubbing sends the step the
// slider is at when the view is ready, not every step it passed). `on()`: the view is there.
export class ViewFollower {
  constructor(on) { this.on = on; this.busy = false; this.next = null; this.sent = null; }

  want(body) {
    if (!this.on()) return;
    this.next = body;
    if (!this.busy) this.send();
  }

  async send() {
    while (this.next) {
      const body = this.next;
      this.next = null;
      this.busy = true;
      try {
        await api("PUT", "/view", body);
        this.sent = body;
      } catch (e) { /* the view is off, or the frame is gone: the console's own message says */ }
      finally { this.busy = false; }
    }
  }
}

export class Replay {
  // `show(frame)`: draw a replayed frame; `back()`: draw the newest state again;
  // `forked(run)`: a fork was made (select it); `ask()`: the frame's extras to ask for;
  // `view`: a ViewFollower, told each frame shown and each return to the newest state
  constructor({ show, back, forked, ask, view }) {
    Object.assign(this, { show, back, forked, ask, view });
    this.box = $("replay");
    this.slider = $("replay-step");
    this.playBtn = $("replay-play");
    this.speedSel = $("replay-speed");
    for (const s of SPEEDS) this.speedSel.add(new Option(`${s}x`, String(s)));
    this.speedSel.value = "4";
    this.slider.addEventListener("input", () => {
      const k = Number(this.slider.value);
      this.stop();
      this.seek(k);
    });
    this.playBtn.addEventListener("click", () => (this.playing ? this.stop() : this.play()));
    $("replay-live").addEventListener("click", () => this.leave());
    $("replay-fork").addEventListener("click", () => this.fork());
    this.select(null);
  }

  // a new run is selected (`record`: GET /runs/{id}, or null)
  // a new run is selected (its id, or null): nothing of the run before stays
  select(id) {
    this.stop();
    this.run = id;
    this.known = false;     // its record has come (the slider's range)
    this.first = 0; this.last = 0; this.running = false;
    this.step = null;       // the step shown; null: the newest state (not replaying)
    this.frame = null;      // the frame shown
    this.busy = false;      // one request at a time; the newest step asked wins
    this.epoch = null;      // the epoch of the steps (a reset starts a new one)
    this.dt = null;         // s per step, from the frames
    this.render();
  }

  // the selected run's record (GET /runs/{id}): its range and status. It may come after
  // the operator moved the slider: a frame asked for stays.
  info(record) {
    if (!record || record.id !== this.run) return;
    this.known = true;
    // a fork's first epoch starts at its parent's step
    this.first = record.parent && record.epoch === 0 ? record.parent_step || 0 : 0;
    this.last = Math.max(this.last, record.steps);
    this.running = record.status === "running";
    this.render();
  }

  get active() { return this.step != null; }

  // a newest state of the selected run: the slider's range follows it; starting the run
  // ends the replay (the newest state is what a running run shows)
  track(s) {
    if (!s || s.run_id !== this.run) return;
    this.known = true;
    if (s.step < this.last && this.active && !this.running) this.leave();  // a reset
    this.last = s.step;
    this.running = s.status === "running";
    if (s.step > 0) this.dt = s.t / s.step;
    if (this.running && this.active) this.leave();
    this.render();
  }

  seek(step) {
    if (!this.run || !this.known) return;  // (no range yet)
    this.step = Math.max(this.first, Math.min(this.last, Math.round(step)));
    this.render();
    this.fetch();
  }

  async fetch() {
    if (this.busy || !this.active) return;
    const k = this.step, run = this.run;
    this.busy = true;
    try {
      const f = await api("GET", `/runs/${run}/frame?step=${k}${this.ask()}`);
      if (run === this.run && this.active) {
        this.frame = f;
        this.epoch = f.epoch;
        say("replay-msg", "");
        if (f.step > 0) this.dt = f.t / f.step;
        this.show(f);
        if (this.view) this.view.want({ run_id: run, step: f.step, epoch: f.epoch });
      }
    } catch (e) {
      if (run === this.run) { this.stop(); say("replay-msg", `frame ${k}: ${e.message}`); }
    } finally {
      this.busy = false;
    }
    if (this.active && this.step !== k) this.fetch();  // the slider moved meanwhile
    this.render();
  }

  // play from the step shown (the first, when showing the newest state) at the speed chosen
  play() {
    if (this.running) return;
    if (!this.active || this.step >= this.last) this.seek(this.first);
    this.playing = true;
    let at = this.step, prev = performance.now();
    const tick = (now) => {
      if (!this.playing) return;
      const dt = this.dt || 0.05;
      at = Math.min(this.last, at + Number(this.speedSel.value) * (now - prev) / 1000 / dt);
      prev = now;
      if (Math.round(at) !== this.step) this.seek(at);
      if (at >= this.last) { this.stop(); return; }
      this.clock = requestAnimationFrame(tick);
    };
    this.clock = requestAnimationFrame(tick);
    this.render();
  }

  stop() {
    this.playing = false;
    if (this.clock) cancelAnimationFrame(this.clock);
    this.clock = null;
    if (this.playBtn) this.render();
  }

  // back to the newest state
  leave() {
    this.stop();
    if (!this.active) return;
    this.step = null; this.frame = null;
    this.back();
    if (this.view) this.view.want({ run_id: this.run });
    this.render();
  }

  async fork() {
    if (!this.run) return;
    const step = this.active ? this.step : this.last;
    const body = { step };
    if (this.active && this.epoch != null) body.epoch = this.epoch;
    try {
      const run = await api("POST", `/runs/${this.run}/fork`, body);
      say("replay-msg", "");  // (the fork's header names its parent)
      this.forked(run);
    } catch (e) { say("replay-msg", `fork: ${e.message}`); }
  }

  render() {
    const on = !!this.run && this.known;
    this.box.hidden = !on;
    if (!on) return;
    const s = this.slider;
    s.min = String(this.first); s.max = String(Math.max(this.first, this.last));
    s.disabled = this.running;
    s.value = String(this.active ? this.step : this.last);
    this.playBtn.disabled = this.running;
    this.playBtn.textContent = this.playing ? "⏸" : "▶";
    this.playBtn.title = this.running ? "pause the run to look back" : (this.playing ? "pause the replay" : "replay from here");
    $("replay-live").disabled = !this.active;
    const f = this.frame;
    const kept = f && f.kept_every > 1 ? `, stored every ${f.kept_every} steps here` : "";
    setText($("replay-label"), this.active
      ? `replay: step ${this.step}${f && f.step === this.step ? `, t = ${f.t.toFixed(2)} s${kept}` : " …"}`
      : (this.running ? "live (pause to look back)" : `newest: step ${this.last}`));
  }
}

// The selected run's WebSocket stream and the connection badge. A stream that drops, or a
// request that gets no answer, starts the reconnect: the server's health is tried after
// 0.5 s, doubling to 10 s at most, the badge saying "reconnecting (attempt n, next try in
// s)" ("offline" once the wait is at its cap); when the server answers again the badge says
// "online" and `resync` brings the console back (runs, the selected run, its cells, the 3D
// view), which reopens the stream.
import { API, api, b64url, token } from "./api.js";
import { setClass, setText } from "./dom.js";

export const BACKOFF = { first: 0.5, cap: 10 };  // s
const LIVE = ["created", "running", "paused"];  // a run with a stream

export class Link {
  constructor(badge, { onState, resync, onAuth }) {
    this.badge = badge;
    this.onState = onState;  // a state frame
    this.resync = resync;    // the server answers again
    this.onAuth = onAuth;    // the stream was refused for want of the token
    this.ws = null;
    this.run = null;         // the run whose stream is wanted
    this.live = false;       // it has a stream (a stored-only run has none)
    this.status = "connecting";
    this.attempt = 0;        // failed tries since the server last answered
    this.refusals = 0;       // handshakes refused since the last frame
    this.timer = null;
    this.tick = null;
  }

  get online() { return this.status === "online" || this.status === "connecting"; }

  show(status, text) {
    this.status = status;
    setText(this.badge, text || status);
    setClass(this.badge, `badge conn ${status}`);
  }

  up() { if (this.status === "connecting") this.show("online"); }

  // open the stream of run `id` (null: none), closing the one before
  open(id) {
    this.drop();
    if (id !== this.run) this.refusals = 0;
    this.run = id;
    this.live = false;
    if (!id || !this.online) return;
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const url = `${proto}://${location.host}${API}/runs/${id}/stream`;
    const t = token();
    const ws = t ? new WebSocket(url, ["covcon", `bearer.${b64url(t)}`]) : new WebSocket(url);
    this.ws = ws;
    this.live = true;
    let opened = false;
    ws.onopen = () => { opened = true; };
    ws.onmessage = (ev) => {
      if (this.ws !== ws) return;
      this.attempt = 0;
      this.refusals = 0;
      this.up();
      this.onState(JSON.parse(ev.data));
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;  // one this console closed itself
      this.ws = null;
      this.live = false;
      if (!opened) { this.refused(id); return; }
      if (ev.code === 4404) return;  // a stored-only run: its state comes by REST
      if (ev.code === 4401 || ev.code === 4403) { this.onAuth(); return; }
      this.lost();
    };
  }

  // A stream refused at its handshake (the browser tells no reason): the server is gone
  // (the request fails, and the reconnect starts), it has no stream for a stored-only run
  // (none is wanted), or the run is live and the stream is tried again a little later.
  async refused(id) {
    this.refusals += 1;
    let row;
    try { row = await api("GET", `/runs/${id}`); } catch (e) { return; }
    if (this.run !== id || this.ws || !this.online) return;
    if (LIVE.includes(row.status) && this.refusals <= 5) {
      setTimeout(() => { if (this.run === id && !this.ws && this.online) this.open(id); }, 500 * this.refusals);
    }
  }

  drop() {
    const ws = this.ws;
    this.ws = null;
    if (ws) { ws.onopen = null; ws.onmessage = null; ws.onclose = null; ws.close(); }
  }

  // the server went away (the stream dropped, or a request got no answer)
  lost() {
    if (!this.online) return;  // a try is already due
    this.drop();
    this.retry();
  }

  retry() {
    const wait = Math.min(BACKOFF.cap, BACKOFF.first * 2 ** this.attempt);
    this.attempt += 1;
    const due = performance.now() + wait * 1000;
    const word = wait >= BACKOFF.cap ? "offline" : "reconnecting";
    const say = () => {
      const left = Math.max(0, (due - performance.now()) / 1000);
      this.show(word, `${word} (attempt ${this.attempt}, next try in ${left.toFixed(1)} s)`);
    };
    say();
    clearInterval(this.tick);
    this.tick = setInterval(say, 250);
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.try(), wait * 1000);
  }

  async try() {
    clearInterval(this.tick);
    let answered = false;
    try {  // any answer will do (a 401 too: the server is up); a hung one counts as none
      await fetch(`${API}/health`, { cache: "no-store", signal: AbortSignal.timeout(5000) });
      answered = true;
    } catch (e) { answered = false; }
    if (!answered) { this.retry(); return; }
    this.show("online");
    const run = this.run;
    try { await this.resync(run); } catch (e) { /* the next drop retries */ }
  }
}

// The agents table: a row per agent, kept by agent id and updated in place, with its health
// slider, the faulty box and hold / resume. A control the operator is touching (pointer down
// on it, a value moved but not yet sent, or its edit still on its way) is not overwritten;
// everything else in the table follows every state.
import { el, setText, syncRows } from "./dom.js";

const busy = new Set();  // controls not to overwrite now
let last = null;         // the newest agents shown: a control let go shows their value
const release = (c) => { delete c.dataset.moved; busy.delete(c); if (last) showAgents(...last); };
window.addEventListener("pointerup", () => { for (const c of [...busy]) if (!c.dataset.moved && !c.dataset.sending) release(c); });
window.addEventListener("pointercancel", () => { for (const c of [...busy]) if (!c.dataset.sending) release(c); });

// [what, where]: ["ROS 2 rmw_zenoh", "/cf1 crazyswarm2"], ["CovCon Zenoh", ""], ["simulated", ""]
export function linkLabel(ln) {
  if (ln.kind === "ros2") return [`ROS 2 ${ln.dialect}`, `${ln.namespace} ${ln.profile}`];
  return [ln.kind === "zenoh" ? "CovCon Zenoh" : "simulated", ""];
}

// `edit(agentId, what, control)`: what is "health", "faulty", "hold" or "resume"; a promise
export function showAgents(table, agents, edit) {
  last = [table, agents, edit];
  syncRows(table.tBodies[0], agents, (a) => a.id,
    (id) => {
      const health = el("input", { type: "range", min: 0, max: 1, step: 0.05, "data-f": "health" });
      const faulty = el("input", { type: "checkbox", "data-f": "faulty" });
      const button = el("button", { "data-f": "hold" }, "hold");
      const send = async (c, what) => {
        c.dataset.sending = "1";
        busy.add(c);
        try { await edit(id, what, c); } finally { delete c.dataset.sending; release(c); }
      };
      for (const c of [health, faulty, button]) {
        c.addEventListener("pointerdown", () => busy.add(c));
        c.addEventListener("blur", () => { if (!c.dataset.sending && busy.has(c)) release(c); });
      }
      health.addEventListener("input", () => { health.dataset.moved = "1"; busy.add(health); });
      health.addEventListener("change", () => send(health, "health"));
      faulty.addEventListener("change", () => send(faulty, "faulty"));
      button.addEventListener("click", () => send(button, button.dataset.f));
      return el("tr", {}, el("td"), el("td"), el("td", {}, el("span"), el("small", { className: "sub" })),
        el("td", {}, health, el("span")),
        el("td", {}, faulty, el("span")), el("td"), el("td"), el("td"), el("td", {}, button));
    },
    (tr, a) => {
      const [id, model, link, health, delay, mode, seen, counts, act] = tr.cells;
      setText(id, a.id); setText(model, a.model);
      const ln = a.link || { kind: a.source === "external" ? "zenoh" : "simulated" };
      const [head, sub] = linkLabel(ln);
      setText(link.firstChild, head); setText(link.lastChild, sub);
      link.title = ln.pose_topic ? `pose ← ${ln.pose_topic}\ncommands → ${(ln.cmd_topics || []).join(", ")}` : "";
      const slider = health.firstChild, box = delay.firstChild, button = act.firstChild;
      if (!busy.has(slider) && Number(slider.value) !== a.health) slider.value = a.health;
      setText(health.lastChild, ` ${a.health.toFixed(2)}`);
      if (!busy.has(box) && box.checked !== a.faulty) box.checked = a.faulty;
      setText(delay.lastChild, ` ${a.delay.toFixed(2)}`);
      setText(mode, a.mode);
      setText(seen, ln.age == null ? "—" : `${ln.age.toFixed(2)}s`);
      setText(counts, ln.kind === "simulated" ? "—" : `${ln.accepted || 0}/${ln.sent || 0}/${ln.rejected || 0}`);
      counts.classList.toggle("warn", (ln.rejected || 0) > 0);
      const next = a.mode === "hold" ? "resume" : "hold";
      if (!busy.has(button) && button.dataset.f !== next) { button.dataset.f = next; setText(button, next); }
    });
}

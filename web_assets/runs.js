// The runs table, newest first, its rows kept by run id.
import { el, setClass, setText, syncRows } from "./dom.js";

// show `runs` (the API's list, oldest first) in `table`; `selected`: the run shown;
// `pick(id)`: a row was clicked
export function showRuns(table, runs, selected, pick) {
  syncRows(table.tBodies[0], runs.slice().reverse(), (r) => r.id,
    (id) => {
      const tr = el("tr", {}, el("td"), el("td"), el("td", {}, el("span")), el("td"), el("td"));
      tr.addEventListener("click", () => pick(id));
      return tr;
    },
    (tr, r) => {
      const [id, name, status, t, steps] = tr.cells;
      setText(id, r.id.slice(0, 6));
      setText(name, r.name);
      setText(status.firstChild, r.status);
      setClass(status.firstChild, `badge ${r.status}`);
      setText(t, r.t.toFixed(2));
      setText(steps, String(r.steps));
      tr.classList.toggle("sel", r.id === selected);
    });
}

export function markSelected(table, id) {
  for (const tr of table.tBodies[0].rows) tr.classList.toggle("sel", tr.dataset.id === id);
}

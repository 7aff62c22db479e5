import json, sys, statistics as st
run = sys.argv[1]
for task in ["translate_long", "translate_long_position", "gap", "gap_position", "step", "step_position", "stairs"]:
    d = json.load(open(f"{run}/plans/{task}__enumerate.json"))["solver"]
    rows = [r for r in d["table"] if not r["status"].startswith(("skipped", "cut"))]
    print(f"{task}: {len(rows)} of {d['n_sequences']} sequences solved in 150 s, mean {st.mean(r['time_s'] for r in rows):.2f} s "
          f"and {st.mean(r['iterations'] for r in rows):.0f} Ipopt iterations each, {sum(r['converged'] for r in rows)} converged")
print("paired over the sequences both forms solved (same schedules, same order):")
for v, p in [("translate_long", "translate_long_position"), ("gap", "gap_position"), ("step", "step_position")]:
    rows = [{r["sequence"]: r for r in json.load(open(f"{run}/plans/{t}__enumerate.json"))["solver"]["table"]
             if not r["status"].startswith(("skipped", "cut"))} for t in (v, p)]
    common = sorted(set(rows[0]) & set(rows[1]))
    ms = [st.median(1e3 * rows[i][s]["time_s"] / max(rows[i][s]["iterations"], 1) for s in common) for i in (0, 1)]
    its = [st.median(rows[i][s]["iterations"] for s in common) for i in (0, 1)]
    print(f"  {v}: {len(common)} sequences, median ms per Ipopt iteration velocity {ms[0]:.1f} / position {ms[1]:.1f}, "
          f"median iterations {its[0]:.0f} / {its[1]:.0f}")

import csv, sys, statistics as st, collections
rows=list(csv.DictReader(open(sys.argv[1])))
n=len(rows); eps=sum(int(r["episodes"]) for r in rows)
c=sum(int(r["collision_episodes"]) for r in rows); ec=sum(int(r["expert_collision_episodes"]) for r in rows)
ratio=[float(r["ratio"]) for r in rows]; prog=[float(r["progress_ratio"]) for r in rows]
aef=sum(float(r["aef"]) for r in rows)/n; eaef=sum(float(r["expert_aef"]) for r in rows)/n
print(f"cells {n}, episodes {eps}; collision episodes {c} (autopilot {ec}; aim <= {ec + 0.05*eps:.0f})")
print(f"mean AEF {aef:.3f} vs autopilot {eaef:.3f} = {aef/eaef:.2f}x; cell ratio median {st.median(ratio):.2f}, worst {max(ratio):.2f}, cells <=1.5x {sum(x<=1.5 for x in ratio)}/{n}")
print(f"progress ratio median {st.median(prog):.2f}, lowest {min(prog):.2f}, cells >=0.9 {sum(x>=0.9 for x in prog)}/{n}, mean {sum(prog)/n:.2f}")
by=collections.defaultdict(list)
for r in rows: by[r["scene"]].append(r)
print("| layout | collision episodes (autopilot) | mean AEF (autopilot) | ratio | worst look | lowest progress |")
print("|---|---:|---:|---:|---:|---:|")
for s,rs in by.items():
    a=sum(float(r["aef"]) for r in rs)/len(rs); e=sum(float(r["expert_aef"]) for r in rs)/len(rs)
    print(f"| `{s}` | {sum(int(r['collision_episodes']) for r in rs)}/{sum(int(r['episodes']) for r in rs)} ({sum(int(r['expert_collision_episodes']) for r in rs)}) | {a:.3f} ({e:.3f}) | {(a/e if e else float('inf')):.2f} | {max(float(r['ratio']) for r in rs):.2f} | {min(float(r['progress_ratio']) for r in rs):.2f} |")
byc=collections.defaultdict(list)
for r in rows: byc[r["condition"]].append(r)
print("| look | collision episodes | mean AEF ratio | median progress |")
for s,rs in byc.items():
    a=sum(float(r["aef"]) for r in rs)/len(rs); e=sum(float(r["expert_aef"]) for r in rs)/len(rs)
    print(f"| {s} | {sum(int(r['collision_episodes']) for r in rs)}/{sum(int(r['episodes']) for r in rs)} | {a/e:.2f} | {st.median(float(r['progress_ratio']) for r in rs):.2f} |")

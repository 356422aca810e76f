"""``lmdrepair robot program``: FANUC ASCII TP source (``.LS``) and a generic ``passes.json``.

Structure per pass as thesis Fig. 4.20::

    ! ** PASS 1 (layer 1) ** ;
    LBL[101] ;
    L P[6] 100mm/sec FINE Tool_Offset,PR[58] ;             approach, approach_mm out along the tool axis
    WAIT 0.20(sec) ;
    TIMER[3]=START ;
    L P[6] 21mm/sec CNT100 COORD TA 0.00sec,CALL RUN_LASER_START Offset,PR[25] ;
    L P[6] 21mm/sec CNT100 COORD TA 0.00sec,DO[50]=ON Offset,PR[69] ;
    L P[7] 18mm/sec CNT100 COORD TA 0.00sec,DO[50]=ON Offset,PR[69] ;
    L P[8] 16mm/sec CNT100 COORD TA 0.00sec,CALL RUN_LASER_STOP Offset,PR[26] ;
    DO[50]=OFF ;
    L P[8] 16mm/sec FINE COORD Tool_Offset,PR[59] ;        retract along the tool axis
    TIMER[3]=STOP ;
    L P[9] 100mm/sec CNT100 COORD ;                        travel (lift, headstock turn, above next)

Differences from the figure, on purpose: approach and retract use ``Tool_Offset``
(the offset PR is along the tool axis at every point, whatever the part's angle),
the powder output is switched off after the laser stop, travel points are
explicit P[] (the safe transitions of :mod:`lmdrepair.robot.transitions`), and
cladding (laser-on) speeds are whole cm/min by default (``program.process_speed_unit``):
whole mm/sec, as in the figure, move a 3.2 mm/s cladding speed by up to 14 %, and the
bead height with it. Laser-off moves keep whole mm/sec.

Group 1 = robot: UF, UT, CONFIG from the IK configuration, X, Y, Z, W, P, R in the
part frame (the toolpaths' values; coordinated motion keeps them relative to the
turning part), plus E1 = rail (mm) when the cell has a rail. Group 2 = headstock J1.
The main program calls numbered sub-programs of at most
``program.max_points_per_program`` positions each, in order; a pass longer than
that continues (laser on) in the next sub-program.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from lmdrepair.errors import InputError, ParameterError
from lmdrepair.io.atomic import atomic_output_dir
from lmdrepair.robot.cell import SPEED_UNIT_MM_S, Cell, below_slowest_speed, fanuc_speed, load_cell, \
    programmed_speed_error_pct
from lmdrepair.robot.check import Analysis, _refuse_inputs, analyse, read_plan
from lmdrepair.robot.solve import config_string


@dataclass
class _Pos:
    xyz: np.ndarray
    wpr: np.ndarray
    config: str
    rail_mm: float
    headstock_deg: float
    tilt_deg: float = 0.0


@dataclass
class _Prog:
    name: str
    lines: list[str] = field(default_factory=list)
    positions: list[_Pos] = field(default_factory=list)

    def pos(self, p: _Pos) -> int:
        self.positions.append(p)
        return len(self.positions)


def _attr(name: str, comment: str, n_lines: int, date: str, groups: str) -> str:
    return (f"/PROG  {name}\n/ATTR\nOWNER\t\t= MNEDITOR;\nCOMMENT\t\t= \"{comment[:16]}\";\nPROG_SIZE\t= 0;\n"
            f"CREATE\t\t= DATE {date}  TIME 00:00:00;\nMODIFIED\t= DATE {date}  TIME 00:00:00;\n"
            f"FILE_NAME\t= ;\nVERSION\t\t= 0;\nLINE_COUNT\t= {n_lines};\nMEMORY_SIZE\t= 0;\n"
            "PROTECT\t\t= READ_WRITE;\nTCD:  STACK_SIZE\t= 0,\n      TASK_PRIORITY\t= 50,\n"
            "      TIME_SLICE\t= 0,\n      BUSY_LAMP_OFF\t= 0,\n      ABORT_REQUEST\t= 0,\n"
            f"      PAUSE_REQUEST\t= 0;\nDEFAULT_GROUP\t= {groups};\nCONTROL_CODE\t= 00000000 00000000;\n")


def _render(prog: _Prog, cell: Cell, comment: str) -> str:
    uf, ut = cell.frames.uf, cell.frames.ut
    out = [_attr(prog.name, comment, len(prog.lines), cell.program.date, "1,1,*,*,*"), "/MN\n"]
    for i, line in enumerate(prog.lines, 1):
        out.append(f"{i:4d}:  {line} ;\n")
    out.append("/POS\n")
    for i, p in enumerate(prog.positions, 1):
        x, y, z = p.xyz
        w, pp, r = p.wpr
        e1 = f",\n\tE1= {p.rail_mm:12.3f}  mm" if cell.rail.enabled else ""
        if cell.headstock.axes == 1:
            g2 = f"\tJ1= {p.headstock_deg:12.3f} deg"
        else:  # 2-axis positioner: J1 tilt (plan j2_deg), J2 rotation (plan j1_deg) (SPEC section 1)
            g2 = f"\tJ1= {p.tilt_deg:12.3f} deg,\tJ2= {p.headstock_deg:12.3f} deg"
        out.append(
            f"P[{i}]{{\n   GP1:\n\tUF : {uf}, UT : {ut},\t\tCONFIG : '{p.config}',\n"
            f"\tX = {x:12.3f}  mm,\tY = {y:12.3f}  mm,\tZ = {z:12.3f}  mm,\n"
            f"\tW = {w:12.3f} deg,\tP = {pp:12.3f} deg,\tR = {r:12.3f} deg{e1}\n"
            f"   GP2:\n\tUF : {uf}, UT : {ut},\n{g2}\n}};\n")
    out.append("/END\n")
    return "".join(out)


def build_programs(an: Analysis) -> tuple[dict[str, str], dict]:
    """LS sources (name -> text, main first) and the ``passes.json`` content."""
    cell, t, js = an.cell, an.plan.table, an.joints
    tilt_pts = an.plan.tilt_deg if an.plan.tilt_deg is not None else np.zeros(len(t.xyz))
    s = an.summary
    if s["unreachable"] or s["limit_violations"]:
        raise ParameterError(f"cell: {s['unreachable']} unreachable points and {s['limit_violations']} joint-limit "
                             "violations: no program written (see `lmdrepair robot check`)")
    if s["transitions_through_part"] or s["transition_points_unreachable"]:
        raise ParameterError(f"cell: {s['transitions_through_part']} transitions through the part, "
                             f"{s['transition_points_unreachable']} unreachable transition points: no program written")
    pg, io_, mo = cell.program, cell.io, cell.motion
    unit = pg.process_speed_unit
    slowest = SPEED_UNIT_MM_S[unit]
    bad = below_slowest_speed(t.speed_mm_s, unit)
    if len(bad):
        hint = " (process_speed_unit: cm/min writes steps of 0.167 mm/s)" if unit == "mm/sec" else ""
        raise InputError(f"{an.plan.source}: row {int(bad[0]) + 2}: speed_mm_s {t.speed_mm_s[bad[0]]:g} is below "
                         f"the slowest cladding speed a program can write in whole {unit} ({slowest:.3g} mm/s){hint}")
    limit = pg.max_points_per_program
    cnt = f"CNT{mo.cnt}" if mo.cnt > 0 else "FINE"

    def speed(v_mm_s: float) -> str:
        """A cladding (laser-on) speed in the cell's unit."""
        return f"{fanuc_speed(v_mm_s, unit)}{unit}"

    def move_speed(v_mm_s: float) -> str:
        """A laser-off speed (approach, retract, travel): whole mm/sec, as the pendant shows them."""
        return f"{fanuc_speed(v_mm_s)}mm/sec"

    coord_t = " COORD" if mo.coord_transitions else ""
    subs: list[_Prog] = []

    def new_sub() -> _Prog:
        p = _Prog(f"{pg.name}_{len(subs) + 1:03d}")
        p.lines += [f"! lmdrepair sub-program {len(subs) + 1}", f"UFRAME_NUM={cell.frames.uf}",
                    f"UTOOL_NUM={cell.frames.ut}"]
        subs.append(p)
        return p

    cur = new_sub()

    def room(n: int) -> _Prog:
        nonlocal cur
        if len(cur.positions) + n > limit and len(cur.positions) > 0:
            cur = new_sub()
        return cur

    def point_pos(i: int) -> _Pos:
        return _Pos(t.xyz[i], t.wpr_deg[i], config_string(js.q_deg[i], int(js.config[i])), float(js.rail_mm[i]),
                    float(an.plan.rotation_deg[i]), float(tilt_pts[i]))

    def travel(tr) -> None:
        """Travel P[]s of a transition (lift ... above), in the program at transition speed."""
        for k, kind in enumerate(tr.path.kind):
            if kind not in ("lift", "travel", "above"):
                continue
            cfg = js.passes[tr.path.to_pass].config if tr.path.to_pass >= 0 else js.passes[tr.path.from_pass].config
            prog = room(1)
            n = prog.pos(_Pos(tr.path.xyz_mm[k], tr.path.wpr_deg[k], config_string(tr.q_deg[k], cfg),
                              float(tr.rail_mm[k]), float(tr.path.headstock_deg[k]),
                              float(tr.path.tilt_deg[k]) if tr.path.tilt_deg is not None else 0.0))
            prog.lines.append(f"L P[{n}] {move_speed(mo.transition_speed_mm_s)} {cnt}{coord_t}")

    passes_meta = []
    travel(an.transitions[0])
    for p in range(t.n_paths):
        a, b = int(t.ptr[p]), int(t.ptr[p + 1])
        first = room(min(b - a, limit))
        lbl = pg.label_base + p + 1
        first.lines += [f"! ** PASS {p + 1} (layer {int(t.layer[a])}) **", f"LBL[{lbl}]"]
        ns = first.pos(point_pos(a))
        first.lines += [f"L P[{ns}] {move_speed(mo.approach_speed_mm_s)} FINE Tool_Offset,PR[{pg.approach_pr}]",
                        f"WAIT {mo.laser_start_wait_s:.2f}(sec)", f"TIMER[{io_.timer}]=START"]
        v0 = speed(t.speed_mm_s[a])
        first.lines += [f"L P[{ns}] {v0} {cnt} COORD TA 0.00sec,CALL {io_.laser_start_routine} "
                        f"Offset,PR[{pg.laser_start_pr}]",
                        f"L P[{ns}] {v0} {cnt} COORD TA 0.00sec,DO[{io_.powder_do}]=ON Offset,PR[{pg.process_pr}]"]
        prog, n_last = first, ns
        pass_subs = [first.name]
        for i in range(a + 1, b):
            nxt = room(1)
            if nxt is not prog:
                prog.lines.append(f"! pass {p + 1} continues in {nxt.name}")
                nxt.lines.append(f"! pass {p + 1} continued, laser on")
                prog = nxt
                pass_subs.append(nxt.name)
            n_last = prog.pos(point_pos(i))
            prog.lines.append(f"L P[{n_last}] {speed(t.speed_mm_s[i])} {cnt} COORD TA 0.00sec,"
                              f"DO[{io_.powder_do}]=ON Offset,PR[{pg.process_pr}]")
        ve = speed(t.speed_mm_s[b - 1])
        prog.lines += [f"L P[{n_last}] {ve} {cnt} COORD TA 0.00sec,CALL {io_.laser_stop_routine} "
                       f"Offset,PR[{pg.laser_stop_pr}]",
                       f"DO[{io_.powder_do}]=OFF",
                       f"L P[{n_last}] {move_speed(mo.approach_speed_mm_s)} FINE COORD "
                       f"Tool_Offset,PR[{pg.retract_pr}]",
                       f"TIMER[{io_.timer}]=STOP"]
        tr = an.transitions[p + 1]
        travel(tr)
        pc = js.passes[p]
        passes_meta.append({
            "pass": p + 1, "layer": int(t.layer[a]), "rows": [a, b], "points": b - a, "sub_programs": pass_subs,
            "config": config_string(js.q_deg[a], pc.config), "rail_mm": pc.rail_mm,
            "laser_on_row": a, "laser_off_row": b - 1,
            "speed_mm_s": [round(float(v), 4) for v in t.speed_mm_s[a:b]],
            "process_time_s": round(float(an.process_time_s[p]), 3),
            "transition_after": {
                "kind": list(tr.path.kind), "xyz_mm": tr.path.xyz_mm.round(4).tolist(),
                "wpr_deg": tr.path.wpr_deg.round(4).tolist(), "headstock_deg": tr.path.headstock_deg.round(4).tolist(),
                "tilt_deg": (tr.path.tilt_deg.round(4).tolist() if tr.path.tilt_deg is not None
                             else [0.0] * len(tr.path.kind)),
                "rail_mm": tr.rail_mm.round(3).tolist(), "time_s": round(tr.time_s, 3),
                "min_clearance_mm": round(tr.path.min_travel_clearance_mm, 4)
                if np.isfinite(tr.path.min_travel_clearance_mm) else None},
        })
    main = _Prog(pg.name)
    main.lines += [f"! lmdrepair: {t.n_paths} passes, {len(t.xyz)} points",
                   f"! PR[{pg.approach_pr}] tool offset Z -{mo.approach_mm:g} mm (approach)",
                   f"! PR[{pg.retract_pr}] tool offset Z -{mo.retract_mm:g} mm (retract)",
                   f"! PR[{pg.laser_start_pr}] PR[{pg.laser_stop_pr}] PR[{pg.process_pr}] zero offsets (trim)",
                   f"UFRAME_NUM={cell.frames.uf}", f"UTOOL_NUM={cell.frames.ut}"]
    main.lines += [f"CALL {sp.name}" for sp in subs]
    texts = {main.name: _render(main, cell, "lmdrepair main")}
    for sp in subs:
        texts[sp.name] = _render(sp, cell, "lmdrepair")
    meta = {
        "units": "mm, deg, mm/s, s; positions in the part (user) frame, W,P,R fixed-axis XYZ (FANUC)",
        "toolpaths": an.plan.source,
        "main_program": main.name,
        "sub_programs": [{"name": sp.name, "positions": len(sp.positions)} for sp in subs],
        "max_points_per_program": limit,
        "process_speed_unit": unit,
        "programmed_speed_error_max_pct": round(programmed_speed_error_pct(t.speed_mm_s, unit), 3),
        # the laser stays on across the return and the next CALL; whether the controller blends the motion
        # there is its own matter, so these passes are named for the operator to check on the dry run
        "passes_across_sub_programs": [m["pass"] for m in passes_meta if len(m["sub_programs"]) > 1],
        "laser": {"on": f"CALL {io_.laser_start_routine} at each pass's first point",
                  "off": f"CALL {io_.laser_stop_routine} at each pass's last point",
                  "powder_do": io_.powder_do, "start_wait_s": mo.laser_start_wait_s},
        "frames": {"uf": cell.frames.uf, "ut": cell.frames.ut},
        "approach_mm": mo.approach_mm, "retract_mm": mo.retract_mm,
        "transition_speed_mm_s": mo.transition_speed_mm_s,
        "cycle_time_s": s["cycle_time_s"],
        "start_transition": {"kind": list(an.transitions[0].path.kind),
                             "xyz_mm": an.transitions[0].path.xyz_mm.round(4).tolist()},
        "passes": passes_meta,
    }
    return texts, meta


def program_toolpaths(toolpaths: str | os.PathLike, out_dir: str | os.PathLike, cell_path=None, plan_json=None,
                      ) -> tuple[Analysis, dict[str, str], dict]:
    """``lmdrepair robot program``: write ``<NAME>.LS``, ``<NAME>_001.LS`` ..., ``passes.json``, ``check.json``.

    Returns the analysis, the LS sources (name -> text, main first) and the ``passes.json`` content."""
    cell = load_cell(cell_path)
    plan = read_plan(toolpaths, plan_json, cell)
    _refuse_inputs(out_dir, [toolpaths, plan_json, cell_path])
    an = analyse(plan, cell)
    texts, meta = build_programs(an)
    with atomic_output_dir(out_dir) as stage:
        for name, text in texts.items():
            (stage / f"{name}.LS").write_text(text, encoding="utf-8")
        (stage / "passes.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        (stage / "check.json").write_text(json.dumps(an.summary, indent=2) + "\n", encoding="utf-8")
    return an, texts, meta

"""Every method the study measures, by the name its metrics use: label, colour, decoder, curve.

One table (METHODS) that the plots and the figure notebooks read, so a method added to the
study is one entry here, not a label in one file and a colour in another. A row's name is
the key of its returns in every metrics file (`method` column / `methods` mapping).

- `stage`: the pipeline stage that measures it (its results: `cdpc.results.StageResults`);
- `label`: the legend and tick label of the method's return;
- `color`: its colour in every figure (Okabe–Ito based, readable by colour-blind readers);
- `decoder`: for a method whose output includes a target→source state decoder, the
  decoder's own name (held-out preference accuracy is the decoder's, not the policy's);
- `curve_axis`: the x axis of its validation curve along training, where it has one;
- `decoder_panel`: for the planner run with a method's decoder along that method's
  training, the panel title in the every-method decoder curves (Fig. 6, Fig. 8);
- `planner`: for CDPC with another planner, that planner's name in params `mpc`.
"""

from __future__ import annotations

from dataclasses import dataclass

# Okabe–Ito: readable by colour-blind readers, distinct in greyscale print.
PALETTE = {
    "CDPC": "#0072B2",
    "DCC": "#D55E00",
    "CMD": "#009E73",
    "CAT-TR": "#CC79A7",
    "SAC-Off-TR": "#E69F00",
    "SAC-Off-RM": "#56B4E9",
    "BC": "#999999",
    "expert": "#000000",
}


@dataclass(frozen=True)
class Method:
    stage: str
    label: str
    color: str
    decoder: str | None = None
    curve_axis: str | None = None
    decoder_panel: str | None = None
    planner: str | None = None


METHODS: dict[str, Method] = {
    "cdpc": Method("evaluate", "CDPC (random shooting)", PALETTE["CDPC"], decoder="CDPC",
                   curve_axis="decoder training iterations", decoder_panel="CDPC's decoder", planner="random_shooting"),
    # DCC's own vermillion: CDPC without L_pref takes it; DCC a darker shade, to keep the two apart
    "cdpc_no_pref": Method("evaluate", "CDPC w/o L_pref", "#D55E00", decoder="CDPC w/o L_pref",
                           curve_axis="decoder training iterations"),
    "untrained_decoder": Method("evaluate", "untrained decoder", "#BBBBBB", decoder="untrained decoder"),
    # CDPC's other planners in CDPC's blue family: navy for CEM, pale for MPPI
    "cdpc_cem": Method("evaluate", "CDPC + CEM", "#08306B", planner="cem"),
    "cdpc_mppi": Method("evaluate", "CDPC + MPPI", "#9ECAE1", planner="mppi"),
    "bc": Method("evaluate", "BC", PALETTE["BC"]),
    "expert": Method("evaluate", "target expert", PALETTE["expert"]),
    "random": Method("evaluate", "uniform random", "#E69F00"),
    "zero_action": Method("evaluate", "zero action", "#444444"),
    "bc_top_10": Method("baselines", "BC-top-10%", "#AAAAAA"),
    "bc_top_20": Method("baselines", "BC-top-20%", "#888888"),
    "bc_top_50": Method("baselines", "BC-top-50%", "#666666"),
    "sac_off_tr": Method("sac_off_tr", "SAC-Off-TR (true reward)", PALETTE["SAC-Off-TR"]),
    "sac_off_rm": Method("baselines", "SAC-Off-RM", PALETTE["SAC-Off-RM"]),
    "dcc": Method("dcc", "DCC (π_src through its maps)", "#8C3B00", decoder="DCC"),
    "cmd": Method("cmd", "CMD (π_src through its maps)", PALETTE["CMD"], decoder="CMD"),
    "cat_tr": Method("cat_tr", "CAT-TR (PPO, true reward)", PALETTE["CAT-TR"], decoder="CAT-TR (true reward)"),
    "naive_cdpc": Method("naive_cdpc", "naive CDPC (action encoder)", "#882255", curve_axis="action-encoder training iterations"),
    "mpc_dcc": Method("dcc", "planner + DCC decoder", "#8C3B00", curve_axis="DCC training steps",
                      decoder_panel="DCC's state map"),
    "mpc_cmd": Method("cmd", "planner + CMD decoder", PALETTE["CMD"], curve_axis="CMD training steps",
                      decoder_panel="CMD's state map"),
    "mpc_cat_tr": Method("cat_tr", "planner + CAT-TR decoder", PALETTE["CAT-TR"], curve_axis="CAT-TR PPO timesteps",
                         decoder_panel="CAT-TR's state encoder (true reward)"),
}


def stages() -> tuple[str, ...]:
    """The stages that measure methods, in table order (the order of the summary's rows)."""
    return tuple(dict.fromkeys(m.stage for m in METHODS.values()))


def curve_stages() -> tuple[str, ...]:
    """The stages with a validation curve along training: those of a method with a curve axis."""
    with_curves = {m.stage for m in METHODS.values() if m.curve_axis}
    return tuple(stage for stage in stages() if stage in with_curves)


def method_label(name: str) -> str:
    """The method's label; a name the table lacks is its own label."""
    return METHODS[name].label if name in METHODS else name


def method_color(name: str, default: str | None = None) -> str | None:
    return METHODS[name].color if name in METHODS else default


def decoders() -> dict[str, str]:
    """Methods with a state decoder → the decoder's name (preference accuracy), in table order."""
    return {name: m.decoder for name, m in METHODS.items() if m.decoder}


def decoder_curves() -> dict[str, str]:
    """The planner-with-a-method's-decoder curves → their x axis (Fig. 6's every-method panels)."""
    return {name: m.curve_axis for name, m in METHODS.items() if m.decoder_panel}


def decoder_panels() -> dict[str, str]:
    return {name: m.decoder_panel for name, m in METHODS.items() if m.decoder_panel}


def planner_method(planner: str) -> str:
    """The method name of CDPC with `planner` (params mpc): cdpc, cdpc_cem, cdpc_mppi."""
    return next(name for name, m in METHODS.items() if m.planner == planner)

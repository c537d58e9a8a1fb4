"""`jarc reproduce quarter-car|cylinder` (also `seed1|seed2`): a paper's study with its
figures, `report.md` and `metrics.json` (`jarc.studies.quarter_car.reproduce`,
`jarc.studies.cylinder.reproduce`)."""

from ._common import enable_x64, writable_out


#: The studies by command name, with the seed names they are also known by.
STUDIES = {
    "quarter-car": ("seed1", "seed 1 (Chantranuwathana & Peng): Figs. 4-16, claims, calibration"),
    "cylinder": ("seed2", "seed 2 (Chen et al. 2025): Table I, Figs. 4-10, claims, Zeno run"),
}


def register(subparsers, summary: str) -> None:
    rep = subparsers.add_parser("reproduce", help=summary, description=__doc__)
    papers = rep.add_subparsers(dest="paper", required=True)
    for name, (alias, text) in STUDIES.items():
        p = papers.add_parser(name, aliases=[alias], help=text)
        p.add_argument("--out", default=f"out/{alias}", help="output directory")
        p.add_argument(
            "--quick",
            action="store_true",
            help="shortened smoke run" + (" (6 s)" if name == "cylinder" else ""),
        )
        p.set_defaults(run=run, study=name)


def run(args) -> dict:
    writable_out(args.out)
    enable_x64()
    from jarc.studies import cylinder, quarter_car

    study = quarter_car if args.study == "quarter-car" else cylinder
    return study.reproduce(args.out, quick=args.quick)

"""The ``farmcoat`` command line: a few lines per command over the library.

Every bad input is a :class:`~farmcoat.errors.FarmcoatError`: printed as one line, exit code 2,
no traceback (Click's own usage errors exit with 2 as well).
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

try:
    import click
except ImportError:  # the core library installs without the command line's extra
    sys.exit(
        "farmcoat: error: click is not installed: the command line needs it; "
        "install farmcoat[jobs] (pip install 'farmcoat[jobs]')"
    )

from ._version import __version__
from .buffers import small_pages_by_default
from .errors import EnvironmentFailure, FarmcoatError
from .threads import env_threads


class Group(click.Group):
    """A click group whose commands turn FarmcoatError and click's usage errors (a bad option value,
    a missing argument) into one line and exit code 2, and EnvironmentFailure (a renderer, broker
    or disk that failed) into one line and exit code 1."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except click.exceptions.NoArgsIsHelpError:
            raise  # a group called bare shows its help
        except click.UsageError as exc:  # a bad option value or a missing argument: one line too
            sub = exc.ctx is not None and exc.ctx.parent is not None
            where = f"{exc.ctx.command_path.split(' ', 1)[1]}: " if sub else ""  # the command, as typed
            click.echo(f"farmcoat: error: {where}{exc.format_message()}", err=True)
            sys.exit(2)
        except FarmcoatError as exc:
            click.echo(f"farmcoat: error: {exc}", err=True)
            sys.exit(2)
        except EnvironmentFailure as exc:
            click.echo(f"farmcoat: error: {exc}", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("farmcoat: interrupted", err=True)
            sys.exit(130)


@click.group(cls=Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="farmcoat")
def main():
    """farmcoat: coats of non-intersecting feathers, scales, quills and fur grown along field lines.

    Grow a coat on a mesh (coat), run a job's frames locally (run) or on a farm (submit, worker),
    and check renders against golden images (check, bless). `farmcoat COMMAND --help` for more.
    """
    small_pages_by_default()  # before a command imports numpy
    env_threads()  # a bad FARMCOAT_THREADS is refused before any work, not at a frame's render


# -- the coat core ---------------------------------------------------------------------------------
def field_options(fn):
    """The field parameters of FIELD.md as options (defaults: the paper's owl, Figure 6)."""
    options = [
        click.option("--n1", type=float, default=0.5, show_default=True, help="Repulsion from the surface."),
        click.option("--n2", type=float, default=1.0, show_default=True, help="Cut-over distance (> 0)."),
        click.option("--k1", type=float, default=8.0, show_default=True, help="Decay of the normal term (>= 0)."),
        click.option("--k2", type=float, default=8.0, show_default=True, help="Decay of the tangent term (>= 0)."),
        click.option("--b", "b", type=float, default=0.01, show_default=True, help="Normal weight in the width field."),
        click.option("--neighbours", type=int, default=10, show_default=True, help="Nearest vertices summed (K)."),
    ]
    for option in reversed(options):
        fn = option(fn)
    return fn


@main.command()
@click.argument("mesh", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--keys",
    "keys_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="YAML file with a keys: list, in a job's key syntax (vertex or near, curve).",
)
@click.option("--frame", type=int, default=None, help="Frame at which to evaluate keyframed keys (default: first).")
@click.option(
    "--template",
    default="builtin:contour",
    show_default=True,
    help="builtin:NAME (contour, flight, scale, quill, clump) or a mesh file.",
)
@field_options
@click.option(
    "--orientation",
    type=click.Choice(["heat", "diffusion"]),
    default="heat",
    show_default=True,
    help="How keys are extended over the surface (diffusion: the paper's, for comparison).",
)
@click.option("--rigid", is_flag=True, help="Lay feathers rigidly on the tangent planes (the paper's Figure 4a).")
@click.option("--every", type=int, default=None, help="Place a feather on every k-th vertex only.")
@click.option("--spacing", type=float, default=None, help="Thin roots so that no two are closer than this.")
@click.option("--count", type=int, default=None, help="Pick this many well-spread roots.")
@click.option("--scale", type=float, default=1.0, show_default=True, help="Multiply every feather's size.")
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Coat mesh to write (.ply keeps feather ids; .obj, .glb, .stl).",
)
@click.option(
    "--arrows",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the orientation field as arrows (a mesh, like the paper's Figure 2a).",
)
@click.option(
    "--field-lines",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write field lines from the roots as OBJ polylines (Figure 2b).",
)
@click.option("--line-step", type=float, default=None, help="Field-line step (default: mean feather size / 10).")
@click.option("--line-count", type=int, default=20, show_default=True, help="Points per field line.")
def coat(
    mesh,
    keys_path,
    frame,
    template,
    n1,
    n2,
    k1,
    k2,
    b,
    neighbours,
    orientation,
    rigid,
    every,
    spacing,
    count,
    scale,
    out,
    arrows,
    field_lines,
    line_step,
    line_count,
):
    """Grow one coat on MESH and write it to --out.

    \b
    Example:
      farmcoat coat scenes/assets/spot.obj --keys scenes/spot/keys.yaml \\
          --template builtin:contour --n1 0.3 --n2 0.03 --out out/spot-coat.ply --arrows out/spot-arrows.ply
    """
    from .animation.static import read_mesh
    from .coat import CoatInputs, Roots, Surface, grow
    from .feather import Template
    from .job import load_keys_file
    from .keys import key_vectors_static

    V, F = read_mesh(mesh)
    surface = Surface(V, F, name=str(mesh))
    keys, vectors = key_vectors_static(load_keys_file(keys_path), V, F, frame)
    spec = CoatInputs(
        Template.from_spec(template),
        keys,
        vectors,
        n1=n1,
        n2=n2,
        k1=k1,
        k2=k2,
        b=b,
        neighbours=neighbours,
        roots=Roots.thinned(every, spacing, count),
        scale=scale,
        orientation=orientation,
        deform="rigid" if rigid else "field",
    )
    grown = grow(surface, spec)
    if arrows:
        grown.write_arrows(arrows)
    if field_lines:
        grown.write_field_lines(field_lines, line_step, line_count)
    grown.coat().save(out)
    click.echo(f"{out}: {len(grown.roots)} feathers of {len(spec.template.vertices)} vertices")


_SHAPE_OPTIONS = (
    ("length", float, "Feather length (the family's is 1)."),
    ("width", float, "Widest full width of the two vanes, as a fraction of the length."),
    ("profile", click.Choice(["round", "blade", "fan"]), "Width from base to tip: round, blade or fan."),
    ("base_width", float, "Width at the base, as a fraction of --width."),
    ("curvature", float, "Sideways bend of the rachis (+x) at the tip."),
    ("arch", float, "Downward bend of the rachis (-z) at the tip."),
    ("cup", float, "Curl of the vanes across the width (+z at the edges)."),
    ("asymmetry", float, "Outer vane 1-a, inner vane 1+a times half the width (0 <= a < 0.9)."),
    ("notch", float, "Emargination: the inner vane narrows by this fraction at 70% of the length."),
    ("split", int, "Number of notches cut into the tip (0: a whole tip)."),
    ("split_depth", float, "Depth of those notches, as a fraction of the length."),
    ("rachis", float, "Height of the shaft's ridge at the base."),
    ("rows", int, "Grid rows along the length."),
    ("cols", int, "Grid columns across the width (odd)."),
)


def _shape_options(fn):
    for name, kind, text in reversed(_SHAPE_OPTIONS):
        fn = click.option(f"--{name.replace('_', '-')}", name, type=kind, default=None, help=text)(fn)
    return fn


@main.command()
@click.argument("name", required=False)
@click.option(
    "--family",
    type=click.Choice(["contour", "covert", "primary", "secondary", "rectrix", "down"]),
    default=None,
    help="A vaned feather of this family (with uv), shaped by the options below.",
)
@_shape_options
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Mesh file to write (.obj keeps the polygons and the uv; .ply, ...).",
)
def template(name, family, out, **shape):
    """Write the built-in template NAME (contour, flight, scale, quill, clump, vane_contour, covert,
    primary, secondary, rectrix, down), or a vaned feather of a --family with its shape options,
    to a mesh file, as a starting point for your own."""
    from .feather import Template

    given = {k: v for k, v in shape.items() if v is not None}
    if (name is None) == (family is None):
        raise click.UsageError("give a built-in NAME or --family, not both")
    if name is not None:
        if given:
            raise click.UsageError(f"--{next(iter(given)).replace('_', '-')} shapes a --family only")
        Template.builtin(name).save(out)
        click.echo(f"{out}: builtin:{name}")
        return
    from .templates import family as build_family

    vertices, faces, uv = build_family(family, **given)
    label = f"family {family}" + "".join(
        f" {k}={v:g}" if not isinstance(v, str) else f" {k}={v}" for k, v in given.items()
    )
    Template(vertices, faces, name=label, uv=uv).save(out)
    click.echo(f"{out}: {label}, {len(vertices)} vertices")


# -- jobs -----------------------------------------------------------------------------------------------
def out_option(fn):
    """``--out DIR``: the run directory, in place of the job's ``output``."""
    return click.option(
        "--out",
        "out_dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=None,
        help="Output directory (default: the job's output).",
    )(fn)


def frames_option(fn):
    return click.option(
        "--frames",
        "frames_text",
        default=None,
        metavar="RANGE",
        help="Frames to run instead of the job's (1-48, 1-48x2, 1,5,10-20).",
    )(fn)


def set_option(fn):
    return click.option(
        "--set",
        "settings",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override a job value, e.g. --set render.spp=4 --set coats.0.field.n1=0.6.",
    )(fn)


def _overrides(settings, usd: str | None = None) -> dict:
    """The ``--set`` values, and ``--usd PARTS`` as the job's ``export.usd``."""
    from .job import parse_override

    overrides = dict(parse_override(s) for s in settings)
    if usd is not None:
        from .usd import check_exports

        overrides["export.usd"] = list(check_exports(usd, "--usd"))
    return overrides


def usd_option(fn):
    return click.option(
        "--usd",
        "usd",
        default=None,
        metavar="PARTS",
        help="Also write each frame as a USD stage of PARTS: any of coats,body,curves,barbs "
        "(the job's export.usd; `farmcoat assemble` merges them).",
    )(fn)


def _frames(frames_text):
    if frames_text is None:
        return None
    from .frameranges import parse_frames

    try:
        return parse_frames(frames_text)
    except FarmcoatError as exc:
        raise FarmcoatError(f"--frames: {exc}") from None


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@frames_option
@set_option
def validate(job_file, frames_text, settings):
    """Check JOB_FILE completely (schema, files, vertices, frames, templates, the memory a frame
    needs) without running it.

    A frame that would need more memory than this machine has is refused; for a job meant for a
    bigger render node, set FARMCOAT_MAX_MEMORY_GIB to the memory a frame may use there."""
    from .budget import estimate, gib
    from .runner import prepare_shot

    shot = prepare_shot(job_file, _overrides(settings), _frames(frames_text))
    click.echo(
        f"{job_file}: ok ({len(shot.frames)} frames, {len(shot.job.coats)} coats, "
        f"about {gib(estimate(shot)['total'])} a frame)"
    )


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@frames_option
@set_option
def info(job_file, frames_text, settings):
    """Print a job's frames, body and, per coat, its template and feather count, and the memory
    a frame needs."""
    from . import budget
    from .pipeline import describe
    from .runner import prepare_shot

    shot = prepare_shot(job_file, _overrides(settings), _frames(frames_text))
    click.echo(describe(shot))
    click.echo(budget.describe(shot))


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@frames_option
@set_option
@click.option(
    "--deform",
    type=click.Choice(["field", "rigid", "levels"]),
    default=None,
    help="Measure every coat in this deform mode instead of the job's.",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write every figure as JSON.",
)
def measure(job_file, frames_text, settings, deform, json_path):
    """Measure coat quality with exact tests: intersecting feather pairs, vertices inside the body,
    penetration depth, feathers crossing the body surface, bald fraction and pops, per frame and
    coat (the full coat: no camera culling).

    Exit 1 when a frame exceeds the job's quality: thresholds.
    """
    import json

    from .fileio import atomic_write_text
    from .quality import assess_job

    frames = assess_job(job_file, _frames(frames_text), _overrides(settings), deform=deform)
    for f in frames:
        click.echo(f["summary"] + (f" -- FAIL: {'; '.join(f['problems'])}" if f["problems"] else ""))
    if json_path is not None:
        atomic_write_text(json_path, json.dumps({"job": str(job_file), "frames": frames}, indent=2) + "\n")
    sys.exit(1 if any(f["problems"] for f in frames) else 0)


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@frames_option
@click.option(
    "-j",
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Frames computed at once, each in its own spawned process.",
)
@out_option
@click.option("--coats", "write_coats", is_flag=True, help="Also write each frame's coat as OUT/coats/NAME.####.ply.")
@click.option("--force", is_flag=True, help="Run frames even when their outputs are up to date.")
@set_option
@usd_option
def run(job_file, frames_text, workers, out_dir, write_coats, force, settings, usd):
    """Run JOB_FILE's frames locally in worker processes, with progress, and write the manifest.

    Frames whose outputs exist with the same inputs are skipped. Ctrl-C stops cleanly: finished
    frames are kept, no partial file is left. Exit 0: every frame done; 2: a frame failed on bad
    input; 1: a frame failed otherwise (the renderer, a full disk: running again may pass).
    """
    from .local import run_job

    def progress(done, total, frame, eta, status):
        click.echo(f"\r[{done}/{total}] frame {frame} {status}, ETA {eta:5.1f} s ", nl=False, err=True)

    summary = run_job(
        job_file,
        frames=_frames(frames_text),
        workers=workers,
        out_dir=out_dir,
        write_coats=write_coats,
        progress=progress,
        force=force,
        overrides=_overrides(settings, usd),
    )
    click.echo("", err=True)
    click.echo(summary.describe())
    sys.exit(summary.exit_code)


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--frame", type=int, default=None, help="The frame to compute.")
@click.option(
    "--frames",
    "frames_text",
    default=None,
    metavar="RANGE",
    help="Frames to compute one after another in this process, instead of --frame (a farm task's "
    "chunk: 1-10, 1-47x2, 1,5,10-20); the start-up is paid once.",
)
@out_option
@click.option("--coats", "write_coats", is_flag=True, help="Also write the frame's coat (PLY).")
@set_option
@usd_option
def frame(job_file, frame, frames_text, out_dir, write_coats, settings, usd):
    """Compute one frame, or a chunk of frames, with no queue at all (for SLURM array tasks,
    Deadline, OpenCue ...).

    Exit 0: done; 2: bad input (the job, its files, an output directory that is not writable);
    1: the environment failed (the renderer, a full disk): running again may pass. A chunk stops at
    its first failed frame, with that frame's code."""
    from .fileio import check_writable
    from .runner import execute_frame, shot_for

    if (frame is None) == (frames_text is None):
        raise FarmcoatError("give --frame N or --frames RANGE (one of them)")
    frames = [frame] if frame is not None else _frames(frames_text)
    overrides = _overrides(settings, usd)
    if out_dir is not None:
        check_writable(out_dir, "--out")
    else:
        check_writable(shot_for(job_file, overrides).job.output, "output")  # cached: execute_frame reuses it
    for number in frames:
        record = execute_frame(
            job_file, number, out_dir=out_dir, write_coat=write_coats, overrides=overrides, force=True
        ).record
        click.echo(f"frame {number}: {record['status']} in {record['seconds']} s")
        if record["status"] != "done":
            click.echo(f"farmcoat: error: {record['error']}", err=True)
            sys.exit(2 if record.get("failure") == "input" else 1)


# -- rendering -------------------------------------------------------------------------------------------
@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@out_option
@set_option
def plan(job_file, out_dir, settings):
    """Decide the shot's global choices once, for every frame on every machine: each coat's
    placement, levels plan and levels of detail, kept in OUT/plan/ and recorded in the manifest
    (`run` and `submit` do it before any frame; a farm manager's first task does it with this).

    Prints the feathers kept per coat, the time and the plan's digest."""
    from .runner import plan_job

    shot, made = plan_job(job_file, out_dir=out_dir, overrides=_overrides(settings))
    click.echo(made.describe(shot, made.path))


@main.command()
@click.option(
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write it to this file (default: print it).",
)
def schema(out_file):
    """Write the job file's JSON Schema, for editors: a job that starts with
    `# yaml-language-server: $schema=PATH` is completed and checked as it is typed."""
    from .job.json_schema import job_json_schema_text

    text = job_json_schema_text()
    if out_file is None:
        click.echo(text, nl=False)
    else:
        from .fileio import atomic_write_text

        atomic_write_text(out_file, text)


@main.command()
def doctor():
    """Report the rendering environment: libLLVM versions, CUDA, the Mitsuba variant chosen, POV-Ray."""
    from .render.povray import find_povray
    from .render.variant import doctor_report

    click.echo(doctor_report())
    try:
        click.echo(f"povray: {find_povray()}")
    except FarmcoatError as exc:
        click.echo(f"povray: {exc}")


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--png", is_flag=True, help="Write a tone-mapped PNG beside each EXR.")
@click.option("--sheet", type=click.Path(dir_okay=False, path_type=Path), default=None, help="Contact sheet PNG.")
@click.option("--columns", type=click.IntRange(min=1), default=None, help="Columns of the contact sheet.")
@click.option("--gif", type=click.Path(dir_okay=False, path_type=Path), default=None, help="Animated GIF.")
@click.option("--fps", type=float, default=24.0, show_default=True, help="GIF frame rate.")
def preview(out_dir, png, sheet, columns, gif, fps):
    """Previews of a run's frames (its EXRs): PNGs, a contact sheet, an animated GIF."""
    from .render import preview as pv
    from .rundir import RunDir

    run = RunDir(out_dir)
    paths = run.done_exrs()
    for option, path in (("--sheet", sheet), ("--gif", gif)):
        if path:
            run.refuse_own(path, f"preview {option}")
    if png:
        for path in paths:
            pv.write_png(path.with_suffix(".png"), pv.read_rgba(path))
    if sheet:
        pv.write_contact_sheet(sheet, paths, columns)
    if gif:
        pv.write_gif(gif, paths, fps)
    click.echo(f"{out_dir}: {len(paths)} frames previewed")


# -- golden images --------------------------------------------------------------------------------------
@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--golden",
    "golden_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory of golden EXRs (same file names).",
)
@click.option("--fail", type=float, default=None, help="Per-pixel difference that counts as failing.")
@click.option("--failpercent", type=float, default=None, help="Percent of pixels allowed over --fail.")
@click.option("--hardfail", type=float, default=None, help="Any pixel over this fails the frame.")
@click.option("--warn", type=float, default=None, help="Per-pixel difference that counts as a warning.")
@click.option("--warnpercent", type=float, default=None, help="Percent of pixels allowed over --warn.")
@click.option("--flip", type=float, default=None, help="Largest allowed HDR-FLIP mean.")
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where the HTML report and diff images go (default: OUT_DIR/check).",
)
def check(out_dir, golden_dir, fail, failpercent, hardfail, warn, warnpercent, flip, report_dir):
    """Compare a run's frames with golden images. Exit 0: pass, 1: a frame failed, 2: bad input."""
    from . import check as golden

    thresholds = golden.thresholds_for(
        out_dir,
        {
            "fail": fail,
            "failpercent": failpercent,
            "hardfail": hardfail,
            "warn": warn,
            "warnpercent": warnpercent,
            "flip": flip,
        },
    )
    report = golden.check_dirs(out_dir, golden_dir, thresholds, report_dir=report_dir)
    click.echo("\n".join(report.lines()))
    click.echo(report.summary())
    click.echo(f"report: {report.report_path}")
    sys.exit(report.exit_code)


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--golden",
    "golden_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory to hold the golden EXRs.",
)
@frames_option
def bless(out_dir, golden_dir, frames_text):
    """Accept a run's frames as the new goldens (refusing frames that did not render cleanly)."""
    from . import check as golden

    for path in golden.bless(out_dir, golden_dir, frames=_frames(frames_text)):
        click.echo(f"blessed {path}")


# -- the farm -------------------------------------------------------------------------------------------
def farm_options(fn):
    """Where the farm is: --broker (or FARMCOAT_BROKER) and --farm-dir (or FARMCOAT_FARM_DIR)."""
    fn = click.option(
        "--farm-dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=None,
        help="Farm directory (default: $FARMCOAT_FARM_DIR or ~/.local/share/farmcoat/farm).",
    )(fn)
    return click.option(
        "--broker",
        default=None,
        metavar="URL",
        help="redis://[:PASSWORD@]HOST:PORT/DB or rediss://... (default: $FARMCOAT_BROKER, "
        "else the embedded SQLite broker in the farm directory).",
    )(fn)


def allow_root_option(fn):
    return click.option(
        "--allow-root",
        "allow_roots",
        multiple=True,
        metavar="DIR",
        type=click.Path(file_okay=False, path_type=Path),
        help="A directory under which jobs' inputs and outputs must lie (repeatable; default "
        "$FARMCOAT_ALLOW_ROOTS, else for the embedded farm your home and the temporary "
        "directory; a Redis farm needs one).",
    )(fn)


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@frames_option
@set_option
@click.option(
    "--priority", type=click.IntRange(0, 9), default=0, show_default=True, help="Higher runs first (Redis brokers)."
)
@click.option("--chunk", type=click.IntRange(min=1), default=1, show_default=True, help="Frames per task.")
@out_option
@click.option("--queue", default=None, help="Queue to send the tasks to (default: farmcoat).")
@click.option(
    "--max-attempts",
    type=click.IntRange(min=1),
    default=3,
    show_default=True,
    help="Attempts per frame before it is marked failed.",
)
@click.option(
    "--backoff",
    type=click.FloatRange(min=0),
    default=10.0,
    show_default=True,
    help="Seconds before the first retry; doubled at each attempt.",
)
@click.option("--coats", "write_coats", is_flag=True, help="Also write each frame's coat (PLY).")
@click.option(
    "--dispatch-lease",
    type=click.FloatRange(min=0, min_open=True),
    default=60.0,
    show_default=True,
    help="Seconds a frame's message has to be claimed before the farm sends it again.",
)
@allow_root_option
@farm_options
def submit(
    job_file,
    frames_text,
    settings,
    priority,
    chunk,
    out_dir,
    queue,
    max_attempts,
    backoff,
    write_coats,
    dispatch_lease,
    allow_roots,
    broker,
    farm_dir,
):
    """Enqueue JOB_FILE's frames on the farm (one task per frame or chunk); prints the job id.

    Frames already done or in flight are not enqueued again. The job file, its inputs and the
    output directory must lie under the farm's roots (--allow-root)."""
    from . import farm

    submitted = farm.submit(
        job_file,
        frames=_frames(frames_text),
        priority=priority,
        chunk=chunk,
        out_dir=out_dir,
        queue=queue,
        max_attempts=max_attempts,
        backoff=backoff,
        write_coats=write_coats,
        overrides=_overrides(settings),
        broker=broker,
        farm_dir=farm_dir,
        allow_roots=list(allow_roots) or None,
        dispatch_lease=dispatch_lease,
    )
    click.echo(submitted.describe())


@main.command()
@click.option(
    "-c",
    "--concurrency",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Worker processes (frames rendered at once); cores are divided among them.",
)
@click.option("-Q", "--queues", default=None, help="Comma-separated queues to serve (default: farmcoat).")
@click.option(
    "--lease",
    type=click.FloatRange(min=1),
    default=60.0,
    show_default=True,
    help="Seconds a frame stays claimed without a heartbeat before it is put back.",
)
@click.option("--name", default=None, help="Worker name shown in status (default: host and pid).")
@click.option("--loglevel", default="INFO", show_default=True, help="Celery log level.")
@allow_root_option
@farm_options
def worker(concurrency, queues, lease, name, loglevel, allow_roots, broker, farm_dir):
    """Start farm workers that render frames until stopped (Ctrl-C or SIGTERM: a warm shutdown).

    They render only jobs whose files and output lie under the farm's roots (--allow-root)."""
    from .farm.worker import run_worker

    sys.exit(
        run_worker(
            concurrency=concurrency,
            queues=queues.split(",") if queues else None,
            broker=broker,
            farm_dir=farm_dir,
            lease=lease,
            name=name,
            loglevel=loglevel,
            allow_roots=list(allow_roots) or None,
        )
    )


@main.command()
@click.argument("job_id", required=False)
@farm_options
def status(job_id, broker, farm_dir):
    """Progress of every job, or per frame of JOB_ID: state, attempts, worker, time."""
    from . import farm

    handle = farm.open_farm(broker, farm_dir)
    click.echo(farm.format_status(farm.status(job_id, farm=handle), handle, detail=job_id is not None))


@main.command()
@click.argument("job_id")
@farm_options
def cancel(job_id, broker, farm_dir):
    """Stop JOB_ID: queued frames are dropped, frames being rendered finish."""
    from . import farm

    click.echo(f"{job_id}: {len(farm.cancel(job_id, broker=broker, farm_dir=farm_dir))} frames cancelled")


@main.command()
@click.argument("job_id")
@click.option("--failed", "which", flag_value="failed", default=True, help="Retry failed frames (default).")
@click.option("--cancelled", "which", flag_value="cancelled", help="Retry failed and cancelled frames.")
@farm_options
def retry(job_id, which, broker, farm_dir):
    """Enqueue JOB_ID's failed (or also cancelled) frames again."""
    from . import farm

    frames = farm.retry(job_id, failed_only=which == "failed", broker=broker, farm_dir=farm_dir)
    click.echo(f"{job_id}: {len(frames)} frames enqueued again")


@main.command()
@click.argument("job_id")
@click.argument("frame", type=int)
@farm_options
def logs(job_id, frame, broker, farm_dir):
    """Print the log of FRAME of JOB_ID."""
    from . import farm

    click.echo(farm.logs(job_id, frame, broker=broker, farm_dir=farm_dir), nl=False)


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--slurm", "manager", flag_value="slurm", help="A SLURM array-job script (OUT/NAME.sbatch).")
@click.option("--opencue", "manager", flag_value="opencue", help="An OpenCue job spec (OUT/NAME.cue.xml).")
@click.option(
    "--deadline",
    "manager",
    flag_value="deadline",
    help="An Open Job Description template for Deadline Cloud (OUT/NAME.template.yaml).",
)
@click.option(
    "--script",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="File to write (default: in the output directory, named by the manager).",
)
@frames_option
@set_option
@out_option
@click.option("--coats", "write_coats", is_flag=True, help="Also write each frame's coat (PLY).")
@click.option(
    "--chunk", type=click.IntRange(min=1), default=1, show_default=True, help="Frames per task (one process each)."
)
@click.option(
    "--sbatch",
    "sbatch_options",
    multiple=True,
    metavar="KEY=VALUE",
    help="An #SBATCH option, e.g. --sbatch time=00:30:00 --sbatch partition=render.",
)
@click.option(
    "--farmcoat",
    metavar="COMMAND",
    default=None,
    help="The farmcoat command the tasks run on the workers (default: this farmcoat, by its absolute path).",
)
def export(job_file, manager, script, frames_text, settings, out_dir, write_coats, chunk, sbatch_options, farmcoat):
    """Write a job for a farm manager (SLURM, OpenCue, Deadline) whose first task runs `farmcoat plan`
    and the others, after it, `farmcoat frame`."""
    if manager is None:
        raise FarmcoatError("export: choose a farm manager: --slurm, --opencue or --deadline")
    from .farm.export import running_farmcoat

    frames, overrides = _frames(frames_text), _overrides(settings)
    farmcoat = running_farmcoat() if farmcoat is None else farmcoat
    if manager == "slurm":
        from .farm.export import export_slurm, slurm_companions

        sbatch = {}
        for option in sbatch_options:
            key, sep, value = option.partition("=")
            if not sep or not key:
                raise FarmcoatError(f"--sbatch {option}: expected KEY=VALUE, e.g. time=00:30:00")
            sbatch[key] = value
        path = export_slurm(job_file, script, frames, out_dir, write_coats, overrides, sbatch, chunk, farmcoat)
        plan, submit = slurm_companions(path)
        click.echo(f"{path}: the frames' array job; {plan}: the shot plan's job")
        click.echo(f"submit both with: bash {shlex.quote(str(submit))}  (the plan first, the frames after it)")
        return
    if sbatch_options:
        raise FarmcoatError("--sbatch: only for --slurm")
    from .farm import managers

    write = managers.export_opencue if manager == "opencue" else managers.export_deadline
    path = write(job_file, script, frames, chunk, out_dir, overrides, write_coats=write_coats, farmcoat=farmcoat)
    how = "cuerun / the OpenCue submit tool" if manager == "opencue" else "deadline bundle submit"
    click.echo(f"{path}: submit it with {how} (its plan runs first, the frames after it)")


@main.command()
@farm_options
@click.option(
    "--host", default="127.0.0.1", show_default=True, help="Address to serve on (default: this machine only)."
)
@click.option("--port", type=click.IntRange(min=0, max=65535), default=8025, show_default=True)
@click.option(
    "--timeout",
    type=click.FloatRange(min=0, min_open=True, max=1e6),
    default=30.0,
    show_default=True,
    help="Seconds a connection may send nothing before it is closed.",
)
@click.option(
    "--max-connections",
    type=click.IntRange(min=1, max=10_000),
    default=64,
    show_default=True,
    help="Connections served at once (a thread each); more are answered 503.",
)
def dashboard(broker, farm_dir, host, port, timeout, max_connections):
    """Serve a live page of the farm: jobs, frames by state, thumbnails, logs, cancel and retry.

    Cancel and retry need the token printed on start ($FARMCOAT_DASHBOARD_TOKEN to choose it).
    """
    import os

    from .farm.dashboard import serve

    serve(
        broker=broker,
        farm_dir=farm_dir,
        host=host,
        port=port,
        token=os.environ.get("FARMCOAT_DASHBOARD_TOKEN"),
        timeout=timeout,
        max_connections=max_connections,
    )


@main.command()
@click.argument("out_dir", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option(
    "--usd",
    "usd_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The stage to write (relative: inside OUT_DIR).",
)
@click.option("--name", default=None, help="The job whose frames to take (when OUT_DIR holds several).")
@frames_option
def assemble(out_dir, usd_path, name, frames_text):
    """Merge a run's per-frame USD files into one stage with a time sample per frame."""
    from .usd import assemble as assemble_usd

    path = assemble_usd(out_dir, usd_path, name=name, frames=_frames(frames_text))
    click.echo(f"{path}: {path.stat().st_size} bytes")


# -- the disk cache -------------------------------------------------------------------------------------
@main.group()
def cache():
    """The disk cache of parsed meshes and levels plans ($FARMCOAT_CACHE; every store prunes it,
    least recently used first, to $FARMCOAT_CACHE_MAX, default 8G, 0 or off for no bound)."""


@cache.command("info")
def cache_info():
    """Print the cache's folder and bound, its entries and size per kind, and their least and most
    recent use."""
    from .diskcache import describe

    click.echo(describe())


@cache.command("prune")
@click.option("--max-size", metavar="SIZE", help="Remove the least recently used until at most SIZE remain (500M, 8G).")
@click.option("--older-than", metavar="DAYS", help="Remove the entries not used for DAYS days (a number >= 0).")
@click.option("--all", "everything", is_flag=True, help="Remove every entry.")
def cache_prune(max_size, older_than, everything):
    """Remove entries from the cache (temporaries older than an hour go too; other files in the
    folder are left alone). Give at least one of the options."""
    from . import diskcache

    if max_size is None and older_than is None and not everything:
        raise FarmcoatError("cache prune: give --max-size SIZE, --older-than DAYS or --all")
    try:
        max_bytes = None if max_size is None else diskcache.parse_size(max_size)
    except FarmcoatError as exc:
        raise FarmcoatError(f"--max-size: {exc}") from None
    seconds = None if older_than is None else _days(older_than) * 86400
    if diskcache.cache_dir() is None:
        click.echo(f"cache: off ({diskcache.ENV}=off), nothing to prune")
        return
    removed, freed = diskcache.prune(max_bytes=max_bytes, older_than=seconds, everything=everything)
    left = diskcache.summarise(diskcache.entries())
    click.echo(f"removed {diskcache.summarise(removed)}: freed {diskcache.format_size(freed)}; left {left}")


def _days(text):
    """--older-than's DAYS as a number >= 0."""
    try:
        days = float(text)
    except ValueError:
        days = -1.0
    if not 0 <= days < float("inf"):  # (NaN fails it too)
        raise FarmcoatError(f"--older-than: {text[:40]!r}: must be a number of days >= 0")
    return days


if __name__ == "__main__":
    main()

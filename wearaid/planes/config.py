"""Settings of the planar step detector (normals, tensor voting, Hough clustering)."""

from __future__ import annotations

from dataclasses import dataclass

from wearaid.schema import param


@dataclass(frozen=True)
class VoxelConfig:
    """Image cells and their RANSAC + SVD plane fits (the seed's voxel baseline)."""

    cell_px: int = param(12, help="side of a cell at 320 px image width (scaled with the width)",
                         unit="px", min=2, max=64)
    planes_per_cell: int = param(2, help="planes RANSAC may find in one cell (a cell can "
                                 "straddle a step's edge)", min=1, max=3)
    min_points: int = param(6, help="a plane needs this many points; a sparser cell is a ball "
                            "voxel (no normal)", min=3, max=1000)
    score_points: int = param(16, help="points of a cell that score each RANSAC hypothesis",
                              min=3, max=4096)
    ransac_iterations: int = param(10, help="RANSAC hypotheses per cell and round", min=1,
                                   max=200)
    ransac_inlier_m: float = param(0.015, help="point-to-plane distance of a RANSAC inlier at "
                                   "1 m; grows with depth squared like stereo noise", unit="m",
                                   min=0.001, max=0.2)
    seed: int = param(0, help="seed of the RANSAC sampling (results are reproducible)", min=0)


@dataclass(frozen=True)
class TensorVotingConfig:
    """Tensor voting among voxel centroids (Medioni, Lee, Tang 2000)."""

    sigma_cells: float = param(3.0, help="scale of a voter's field in cell widths at its depth "
                               "(the field grows with distance, as the cells do)", min=0.5,
                               max=10.0)
    sigma_min_m: float = param(0.05, help="smallest scale of the voting field", unit="m",
                               min=0.005, max=1.0)
    reach_sigmas: float = param(2.0, help="votes are cast out to this many sigma", min=1.0,
                                max=5.0)
    max_neighbours: int = param(24, help="voters considered per receiver (nearest first)",
                                min=4, max=200)
    curvature_weight: float = param(
        1.7, help="c of the decay function as c' * sigma^4; 1.7 gives a vote of about 0.01 "
        "at the 45 degree limit and distance sigma", min=0.0, max=100.0,
    )
    passes: int = param(2, help="voting passes (the second votes with the refined sticks)",
                        min=1, max=4)
    self_weight: float = param(1.0, help="weight of a voxel's own initial tensor in its sum",
                               min=0.0, max=100.0)
    confident_residual_m: float = param(
        0.002, help="a voxel fitted with an RMS residual well under this (at 1 m, growing "
        "with depth squared) is confident", unit="m", min=0.0001, max=0.1,
    )
    confident_self_weight: float = param(
        10.0, help="extra weight of a confident voxel's own tensor, so that a thin riser "
        "between two treads is not voted flat", min=0.0, max=1000.0,
    )
    outlier_saliency: float = param(
        0.1, help="a voxel whose surface saliency is below this fraction of the median is an "
        "outlier", min=0.0, max=1.0,
    )


@dataclass(frozen=True)
class ClusterConfig:
    """Hough voting on orientation, then on offset; segments; the final per-point assignment."""

    up_correction_max_deg: float = param(
        6.0, help="the up vector may be corrected by at most this much toward the large level "
        "planes' fitted normal (0 trusts the IMU)", unit="deg", min=0.0, max=30.0,
    )
    up_min_plane_points: int = param(2000, help="a level plane needs this many points to "
                                     "correct the up vector", min=10, max=10000000)
    up_step_band_m: float = param(0.4, help="next to a riser (before a step up, or after "
                                  "one where the ground is the upper level) the ground's band "
                                  "this deep (camera z) is left out of the up fit", unit="m",
                                  min=0.0, max=5.0)
    step_rise_m: tuple[float, float] = param(
        (0.04, 0.3), help="rise of a level over the ground that makes it a step up, for the up fit",
        unit="m", min=0.0, max=2.0)
    up_near_range_m: float = param(3.0, help="the ground is fitted out to this depth to refine "
                                   "the up vector", unit="m", min=0.5, max=20.0)
    up_min_span_m: float = param(0.6, help="the near level that corrects the up vector (its "
                                 "voxels first, then its points) must reach this far in depth "
                                 "(5th to 95th percentile) to correct it by up to "
                                 "up_correction_max_deg: a strip cannot tell the pitch (a "
                                 "tread's risers' smear, or stereo's depth bias at its ends, "
                                 "tilts it)", unit="m", min=0.0, max=10.0)
    up_strip_correction_max_deg: float = param(
        1.0, help="a level shorter than up_min_span_m may correct the up vector by at most this "
        "much (about a walking consumer IMU's gravity error): within it, the strip refines "
        "the IMU; beyond it, the strip is tilted and the IMU is kept", unit="deg", min=0.0,
        max=45.0)
    up_fit_points: int = param(6000, help="about this many of the near ground's points are "
                               "fitted for the up vector (they are strided down to it)", min=100,
                               max=10000000)
    up_recluster_deg: float = param(1.0, help="cluster again when the up vector was corrected "
                                    "by more than this", unit="deg", min=0.01, max=30.0)
    candidates: int = param(5, help="planes each point may choose among (its cell's and "
                            "neighbours')", min=1, max=27)
    angle_bin_deg: float = param(1.0, help="bin of the angle-to-up histogram", unit="deg",
                                 min=0.1, max=10.0)
    horizontal_max_deg: float = param(20.0, help="a plane within this angle of level is "
                                      "horizontal (a 1:12 ramp is 4.8 deg; stereo smears a "
                                      "tread 3 m away into its riser by 10-17 deg)",
                                      unit="deg", min=1.0, max=45.0)
    vertical_min_deg: float = param(70.0, help="a plane at least this far from level is "
                                    "vertical", unit="deg", min=45.0, max=89.0)
    tilted_min_share: float = param(0.5, help="a tilted orientation cluster (neither level nor "
                                    "upright) needs this share of all votes", min=0.0, max=1.0)
    tilted_prominence: float = param(1.25, help="after voting, a tilted cluster is kept only "
                                     "where the voxels' own fits have a tilted peak this many "
                                     "times the valley between it and the level or upright "
                                     "peak", min=1.0, max=10.0)
    downhill_level_max_deg: float = param(
        45.0, help="a plane tilted between the level and upright zones that descends away from "
        "the walker, up to this tilt, is a flight down's treads (its risers face away; stereo "
        "smears the nosings' drops into one slope): level, not 'other' (0: off)", unit="deg",
        min=0.0, max=70.0)
    azimuth_bin_deg: float = param(3.0, help="bin of the vertical planes' azimuth histogram",
                                   unit="deg", min=0.5, max=30.0)
    azimuth_window_deg: float = param(15.0, help="vertical voxels within this azimuth of a "
                                      "peak join it", unit="deg", min=1.0, max=45.0)
    offset_bin_m: float = param(0.01, help="bin of the plane-offset histograms", unit="m",
                                min=0.001, max=0.2)
    offset_sigma_m: float = param(0.005, help="offset uncertainty of a voxel at 1 m (grows "
                                  "with depth squared)", unit="m", min=0.001, max=0.2)
    offset_sigma_max_m: float = param(0.04, help="cap on a voxel's offset uncertainty (a far "
                                      "level beside the ground must still vote its own peak)",
                                      unit="m", min=0.005, max=0.5)
    min_plane_separation_m: float = param(0.035, help="parallel planes closer than this are "
                                          "one (below the 4 cm smallest step)", unit="m",
                                          min=0.005, max=0.5)
    min_upright_separation_m: float = param(
        0.08, help="parallel upright planes closer than this are one (a riser's thin voxels "
        "scatter its offset; the next riser is a tread's depth away)", unit="m", min=0.005,
        max=0.5,
    )
    max_offset_peaks: int = param(24, help="strongest offset-vote peaks examined per "
                                  "orientation cluster", min=1, max=1000)
    ground_straddle_m: float = param(
        0.04, help="an upright segment reaching this far both below and above the ground's "
        "level (its median near it: ground_straddle_median_m), with a level at the ground's "
        "height under it in the image, is the ground's stereo noise, not a face, and rejoins "
        "the ground (0: off)", unit="m", min=0.0, max=0.5)
    ground_straddle_median_m: float = param(
        0.08, help="the median height of such a segment is within this of the ground's level "
        "(stereo noise 4-5 m away scatters a far ground's median by as much)", unit="m",
        min=0.0, max=0.5)
    min_plane_points: int = param(60, help="a plane or segment needs this many points",
                                  min=3, max=100000)
    point_inlier_m: float = param(0.03, help="a point joins a nearby plane within this "
                                  "distance at 1 m (grows with depth squared)", unit="m",
                                  min=0.001, max=0.5)
    point_inlier_max_m: float = param(0.15, help="cap on the per-point inlier distance",
                                      unit="m", min=0.01, max=1.0)
    upright_snap_deg: float = param(
        35.0, help="a plane of a vertical cluster whose free fit is within this of upright is "
        "fitted constrained upright (a riser's thin band cannot fix its tilt); 0 never",
        unit="deg", min=0.0, max=45.0,
    )
    fill_unassigned_px: float = param(
        6.0, help="a point that joined no plane and whose voxel and cell have no class either "
        "(an outlier voxel, a cell too sparse to fit) takes the class of the nearest pixel "
        "that has one, within this many pixels (at 320 px width); 0 leaves it unassigned",
        unit="px", min=0.0, max=64.0,
    )
    edge_snap_px: float = param(
        2.0, help="with the image, a boundary between a level and an upright class moves to "
        "the strongest intensity edge within this many pixels (at 320 px width) across it: "
        "the matching window blurs a depth edge over half its width, while a tread and its "
        "riser, lit from different angles, meet at an edge in the image. 4 px helped the "
        "simulator more but hurt both real stereo frames (shadows and texture edges near a "
        "boundary, KITTI's cars, Middlebury's tyres); 0 leaves them",
        unit="px", min=0.0, max=32.0,
    )
    edge_snap_min_edge: float = param(
        6.0, help="the smallest intensity change (between neighbours, after a blur along the "
        "boundary) a boundary moves to", unit="grey levels", min=0.0, max=255.0,
    )
    edge_snap_ratio: float = param(
        1.5, help="... and it must be this many times the change where the boundary lies",
        min=1.0, max=100.0,
    )
    edge_snap_min_run_px: float = param(
        3.0, help="a boundary moves only where the class on each side of it runs this many "
        "pixels (at 320 px width) along the line searched: speckled classes (a car's curved "
        "body) have no surface edge to find", unit="px", min=1.0, max=64.0,
    )
    edge_snap_blur_px: int = param(
        5, help="the box blur along the boundary's direction before the change is taken "
        "(noise on single pixels makes no edge)", unit="px", min=1, max=31,
    )


@dataclass(frozen=True)
class RiserConfig:
    """Risers rendered between adjacent levels (wearaid/planes/risers.py)."""

    enabled: bool = param(True, help="render the upright face between a level and the one a "
                          "step above it where they meet in the image")
    min_rise_m: float = param(0.04, help="smallest rise between the two levels", unit="m",
                              min=0.0, max=1.0)
    max_rise_m: float = param(0.30, help="largest rise between the two levels", unit="m",
                              min=0.01, max=2.0)
    min_level_points: int = param(300, help="a level takes part with this many points",
                                  min=1, max=1000000)
    min_columns: int = param(12, help="image columns (at 320 px width) in which the two levels "
                             "must meet", min=1, max=10000)
    max_gap_px: float = param(24.0, help="rows (at 320 px width) between the upper level's "
                              "lowest pixel and the lower's highest, at most", unit="px",
                              min=1.0, max=1000.0)
    min_run_px: int = param(3, help="a level's extent in a column counts only runs of this "
                            "many rows (a stray pixel does not move it)", unit="px", min=1,
                            max=100)
    margin_px: float = param(16.0, help="rows (at 320 px width) beyond that gap that the "
                             "rendering may relabel", unit="px", min=0.0, max=100.0)
    flight_enabled: bool = param(
        True, help="three or more levels whose heights are a regular flight's (h0 + k rise) "
        "are taken as its treads: levels of one step are merged, and each takes its step's "
        "height")
    flight_min_steps: int = param(3, help="levels (steps) that make a flight, at least", min=3,
                                  max=100)
    flight_rise_m: tuple[float, float] = param(
        (0.09, 0.22), help="rises a flight may have (building codes: 10-20 cm; a curb's 4 cm "
        "is no flight's)", unit="m", min=0.01, max=1.0)
    flight_tolerance_m: float = param(0.03, help="a level this near its step's height fits the "
                                      "flight", unit="m", min=0.001, max=0.2)
    flight_min_faces: int = param(
        3, help="risers between adjacent steps that must agree before a flight is modelled as "
        "one (two always fit one)", min=2, max=100)
    flight_face_tolerance_m: float = param(
        0.08, help="every riser fitted on its own but one must lie this near where the "
        "flight's evenly spaced, parallel faces put it (the model refitted without that one)",
        unit="m", min=0.0, max=5.0)
    flight_extend_steps: int = param(
        4, help="every ray within a flight's width is cast against it and takes the class of "
        "the surface it meets where its point lies there; the flight goes on beyond its highest "
        "level, a step at a time up to this many, while more points lie on it than on a landing "
        "(-1: no casting)", min=-1, max=50)
    flight_depth_tolerance_at_1m_m: float = param(
        0.03, help="a point this near where its ray meets the flight (along the ray, times its "
        "squared depth in metres) lies on it", unit="m", min=0.0, max=2.0)
    flight_depth_tolerance_m: float = param(
        0.15, help="the largest such distance, however deep the point", unit="m", min=0.0,
        max=2.0)
    plateau_enabled: bool = param(
        True, help="inside a level fitted tilted (a tread and its riser smeared into one plane), "
        "label as riser the rows whose inverse depth keeps the slope down the column of a face "
        "facing the walker, between a rise of min_rise_m-max_rise_m")
    plateau_min_tilt_deg: float = param(10.0, help="a level plane this far from level is "
                                        "searched for risers", unit="deg", min=0.0, max=45.0)
    plateau_upright_max_deg: float = param(
        60.0, help="an upright plane fitted no further than this from level (30 deg or more "
        "off upright: no wall) is a tread and a riser fitted as one: it is searched as a level",
        unit="deg", min=45.0, max=90.0)
    plateau_half_window_px: int = param(3, help="rows (at 320 px width) each side of a pixel "
                                        "over which its inverse depth's slope is fitted",
                                        unit="px", min=1, max=50)
    plateau_tolerance: float = param(
        0.3, help="a pixel is riser-like when its slope is nearer the riser's expected slope "
        "than this fraction of the gap between a level's and a riser's", min=0.01, max=0.5)
    plateau_min_rows: int = param(3, help="riser-like rows (at 320 px width) in a run, at least",
                                  unit="px", min=1, max=100)
    plateau_context_px: int = param(4, help="rows (at 320 px width) above and below a run whose "
                                    "heights tell the rise", unit="px", min=1, max=50)
    plateau_max_depth_m: float = param(
        4.5, help="pixels deeper than this are not searched: beyond it a whole step changes "
        "disparity by under 0.4 px on a 320 px wide cloud, and the riser rows found there gave a "
        "far flight an obstacle's upright face before it was seen as stairs", unit="m", min=0.5,
        max=50.0)
    plateau_min_below_camera_m: float = param(
        0.05, help="pixels less than this below the camera are not searched (a step's treads "
        "and risers lie below the eye; a sign or an awning above it is no flight)", unit="m",
        min=0.0, max=2.0)

    def __post_init__(self) -> None:
        if not self.flight_rise_m[0] < self.flight_rise_m[1]:
            raise ValueError(
                "flight_rise_m: expected [smallest, largest] with smallest < largest, got "
                f"{list(self.flight_rise_m)!r}"
            )


@dataclass(frozen=True)
class FlightBandsConfig:
    """A far flight's treads and risers from the image's bands (wearaid/planes/flight_bands.py)."""

    enabled: bool = param(True, help="with the image, label a far flight's treads and risers "
                          "from the thin and thick bands between its edges")
    min_distance_m: float = param(
        4.5, help="rows nearer than this (horizontally) are left to the planar model; beyond "
        "it a flight's tread is the thinner of its two bands in the image", unit="m", min=0.0,
        max=50.0)
    extend_to_m: float = param(
        3.5, help="a run of bands found beyond min_distance_m goes on nearer, down to this "
        "distance, for as long as its bands keep alternating thin and thick (where a tread "
        "grows to its riser's height they stop alternating, before they could invert); "
        "min_distance_m or more: no further than min_distance_m", unit="m", min=0.0, max=50.0)
    min_height_m: float = param(0.04, help="rows less than this above the ground are no "
                                "flight's", unit="m", min=0.0, max=2.0)
    min_rows_px: int = param(12, help="far rows above the ground (at 320 px width) a strip "
                             "needs", unit="px", min=2, max=1000)
    min_rise_m: float = param(0.25, help="the strip's highest far rows stand this much above "
                              "its lowest (a flight of at least two steps)", unit="m", min=0.0,
                              max=5.0)
    max_correlation: float = param(
        -0.8, help="the correlation of the rows' heights with their image row at most (the "
        "surface climbs up the image)", min=-1.0, max=1.0)
    strip_px: int = param(16, help="columns (at 320 px width) a decision pools; each decides "
                          "its middle half", unit="px", min=2, max=320)
    margin_px: int = param(10, help="rows (at 320 px width) beyond the far rows searched for "
                           "edges (the lowest riser stands on the ground)", unit="px", min=0,
                           max=100)
    min_edge: float = param(8.0, help="a band edge: a change of the strip's mean grey level "
                            "between two rows of at least this, a local maximum",
                            unit="grey levels", min=0.0, max=255.0)
    edge_share: float = param(
        0.15, help="... and at least this share of the strongest change among the rows "
        "searched (a texture's ripple inside a riser is no step's edge)", min=0.0, max=1.0)
    thin_ratio: float = param(1.4, help="a tread's band is this many times thinner than each "
                              "riser's beside it", min=1.0, max=10.0)
    regular_ratio: float = param(1.5, help="each riser's band within this factor of the one "
                                 "below it", min=1.0, max=10.0)
    min_bands: int = param(5, help="bands (treads and risers) in the run, at least", min=2,
                           max=100)
    slope_deg: tuple[float, float] = param(
        (12.0, 72.0), help="the run's points climb at this pitch (a ramp rises at most 5 deg, "
        "a wall is upright; stereo steepens a far flight's 25-35 deg)", unit="deg", min=0.0,
        max=90.0)
    min_width_px: int = param(
        24, help="columns (at 320 px width) of adjacent strips that must each find a flight "
        "(a pole against a textured background is one strip; a flight 0.8 m wide spans 40 px "
        "5 m away)", unit="px", min=1, max=320)
    max_upright_share: float = param(
        0.8, help="the run is no flight where the model already labels more than this share "
        "of its pixels upright (a wall's brick courses)", min=0.0, max=1.0)

    def __post_init__(self) -> None:
        if not self.slope_deg[0] < self.slope_deg[1]:
            raise ValueError(
                "slope_deg: expected [smallest, largest] with smallest < largest, got "
                f"{list(self.slope_deg)!r}"
            )


@dataclass(frozen=True)
class PlanesConfig:
    """The planar step detector."""

    method: str = param("tensor_voting", help="'ransac' (the seed's baseline) or "
                        "'tensor_voting'")
    voxels: VoxelConfig = param(factory=VoxelConfig, help="voxel fits")
    tensor_voting: TensorVotingConfig = param(factory=TensorVotingConfig, help="tensor voting")
    clustering: ClusterConfig = param(factory=ClusterConfig, help="Hough clustering")
    risers: RiserConfig = param(factory=RiserConfig, help="risers rendered between levels")
    flight_bands: FlightBandsConfig = param(factory=FlightBandsConfig,
                                            help="a far flight's steps from the image's bands")
    prior_pitch_deg: float = param(30.0, help="eyepiece pitch assumed when there is no IMU, "
                                   "before the up vector is estimated from the data",
                                   unit="deg", min=-10.0, max=90.0)

    def __post_init__(self) -> None:
        if self.method not in ("ransac", "tensor_voting"):
            raise ValueError(f"method: expected 'ransac' or 'tensor_voting', got {self.method!r}")

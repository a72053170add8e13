// Fingertip labels as the API sends them (server/api/routes/labels.py), and the page's edit state.
// Coordinates are pixels of the full-resolution frames, pixel centres at integers.
export type Visibility = "visible" | "occluded" | "out_of_frame";
export const VISIBILITIES: Visibility[] = ["visible", "occluded", "out_of_frame"];

export interface Tip { u: number; v: number; visibility: Visibility; }
export interface Label {
  id: number; demo_id: number; frame: number; tips: Tip[]; gripper: 0 | 1 | null; source: string;
  labelled_by: string | null; created_at: string; updated_at: string;
}
export interface Prediction { tips: Tip[]; gripper: 0 | 1; confidence: number; model_version: number | null; }
export interface FrameInfo { frame: number; name: string; stamp: number; label: Label | null; prediction: Prediction | null; }
export interface DemoFrames {
  demo_id: number; task: string; scene: string; width: number; height: number; frames: FrameInfo[];
  model_version: number | null;
}
export interface NextFrame {
  demo_id: number; frame: number; name: string; scene: string; task: string; prediction: Prediction | null; reason: string;
}
export interface NextFrames { items: NextFrame[]; model_version: number | null; }
export interface LabelSummary {
  total: number; goal: number; remaining: number; closed: number; open: number; gripper_unknown: number;
  demos: number; scenes: number; model_version: number | null;
}

export interface Edit { tips: [Tip | null, Tip | null]; gripper: 0 | 1 | null; fromPrediction?: boolean; }

export function cloneEdit(e: Edit): Edit {
  return { tips: [e.tips[0] && { ...e.tips[0] }, e.tips[1] && { ...e.tips[1] }], gripper: e.gripper,
           fromPrediction: e.fromPrediction };
}

export function sameEdit(a: Edit, b: Edit): boolean {
  const tip = (x: Tip | null, y: Tip | null) => (x === null || y === null ? x === y
    : x.visibility === y.visibility && (x.visibility === "out_of_frame" || (x.u === y.u && x.v === y.v)));
  return tip(a.tips[0], b.tips[0]) && tip(a.tips[1], b.tips[1]) && a.gripper === b.gripper;
}

// What a frame shows first: its label; else the detector's prediction; else nothing, the gripper
// state unset too: carried over from another frame it was often wrong (a wide-open frame pre-set
// to "closed"), so the annotator picks it for each frame.
export function editFromFrame(f: FrameInfo): Edit {
  if (f.label) {
    const t = f.label.tips;
    return { tips: [{ ...t[0] }, { ...t[1] }], gripper: f.label.gripper };
  }
  if (f.prediction) {
    const t = f.prediction.tips;
    return { tips: [{ ...t[0] }, { ...t[1] }], gripper: f.prediction.gripper, fromPrediction: true };
  }
  return { tips: [null, null], gripper: null };
}

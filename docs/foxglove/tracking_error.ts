// kmpc tracking error: a Foxglove user script (embedded in kmpc-layout.json) that pairs each
// reference point with the state of the same step (the same stamp_ns) and publishes the
// world-frame errors X - X_r, Y - Y_r and the wrapped heading error θ - θ_r.
import { Input } from "./types";

export const inputs = ["/state", "/reference"];
export const output = "/kmpc/tracking_error";

type Output = { stamp_ns: number; x_e: number; y_e: number; theta_e: number };

const states = new Map<number, { x: number; y: number; theta: number }>();

export default function script(
  event: Input<"/state"> | Input<"/reference">,
): Output | undefined {
  const m = event.message as any;
  if (event.topic === "/state") {
    if (m.accepted) {
      states.set(m.stamp_ns, { x: m.x, y: m.y, theta: m.theta });
      if (states.size > 1000) {
        states.delete(states.keys().next().value as number);
      }
    }
    return undefined;
  }
  const s = states.get(m.stamp_ns);
  if (s === undefined) {
    return undefined;
  }
  states.delete(m.stamp_ns);
  const d = s.theta - m.theta;
  return {
    stamp_ns: m.stamp_ns,
    x_e: s.x - m.x,
    y_e: s.y - m.y,
    theta_e: Math.atan2(Math.sin(d), Math.cos(d)),
  };
}

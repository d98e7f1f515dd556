// DMR: the velocity estimate with its 2-sigma band, for the Plot panel (a Foxglove user script).
// /dmr/velocity_estimate holds v1 in twist.linear.x, w1 in twist.angular.z, and the covariance of
// (v1, w1) in entries 0 (v v) and 35 (w w) of the 6x6 row-major covariance.
export const inputs = ["/dmr/velocity_estimate"];
export const output = "/foxglove_script/estimate_band";

export default function script(event) {
  const { twist, covariance } = event.message.twist;
  const v = twist.linear.x;
  const w = twist.angular.z;
  const sv = 2 * Math.sqrt(Math.max(covariance[0], 0));
  const sw = 2 * Math.sqrt(Math.max(covariance[35], 0));
  return { v, v_low: v - sv, v_high: v + sv, w, w_low: w - sw, w_high: w + sw };
}

// ENU metres about the mission origin <-> WGS84 lat/lon (degrees).
//
// A local tangent-plane approximation: east = (lon - lon0) * N(lat0) * cos(lat0),
// north = (lat - lat0) * M(lat0), with M and N the WGS84 meridian and prime-vertical radii of
// curvature at lat0 (altitude ignored). For a lake a few km across this is close to the
// exact ENU conversion the services use (pymap3d.enu2geodetic): checked on the example lake
// (lat 46.96°), 0.1 m off at 1.2 km from the origin, 0.5 m at 2.5 km; it grows with the
// square of the distance, so it is not meant for tens of km.

const A = 6378137.0; // WGS84 semi-major axis (m)
const F = 1 / 298.257223563; // WGS84 flattening
const E2 = F * (2 - F); // first eccentricity squared
const DEG = Math.PI / 180;

/** Metres per radian of latitude (M) and of longitude (N cos lat) at lat0 (degrees). */
export function radii(lat0) {
  const s = Math.sin(lat0 * DEG);
  const w = 1 - E2 * s * s;
  const m = (A * (1 - E2)) / (w * Math.sqrt(w));
  const n = A / Math.sqrt(w);
  return { m, n, nCos: n * Math.cos(lat0 * DEG) };
}

/** A converter for origin {lat0, lon0}; null origin => null. */
export function makeProjection(origin) {
  if (!origin || !isNum(origin.lat0) || !isNum(origin.lon0)) return null;
  const { lat0, lon0 } = origin;
  const r = radii(lat0);
  return {
    lat0,
    lon0,
    /** ENU (x east, y north, m) -> [lat, lon] (Leaflet order). */
    toLatLng(x, y) {
      return [lat0 + y / r.m / DEG, lon0 + x / r.nCos / DEG];
    },
    /** [lat, lon] -> [x, y] ENU m. */
    toEnu(lat, lon) {
      return [(lon - lon0) * DEG * r.nCos, (lat - lat0) * DEG * r.m];
    },
  };
}

/** ENU yaw (rad, 0 = east, counter-clockwise) -> compass bearing (deg, 0 = north, clockwise). */
export function yawToBearing(yaw) {
  const b = 90 - (yaw * 180) / Math.PI;
  return ((b % 360) + 360) % 360;
}

export function isNum(v) {
  return typeof v === "number" && Number.isFinite(v);
}

// Joint roles from the tree's shape and the first pose alone, for rigs no name map of rig-names.js names (or the
// roles their names leave open): the pelvis where the tree first branches, the legs and the upper body by how
// low and high their branches reach, the arms off the path to the head, left and right from where the toes
// point. One of rig.js's two sources of roles. Depends on rig-names.js for the roles' vocabulary.
import { boneChildren, emptyRoles, isJoint, LEG_ROLES } from './rig-names.js';

const jointChildren = (bone) => bone.children.filter(isJoint);

// `at(bone)` is the bone's world position in the first pose.

/** The path from `from` down to the point of its subtree that maximises `score(bone)`; End Sites included. */
function pathToBest(from, score) {
  let bestBone = from;
  let bestScore = score(from);
  const stack = [from];
  while (stack.length > 0) {
    const bone = stack.pop();
    const s = score(bone);
    if (s > bestScore) [bestBone, bestScore] = [bone, s];
    stack.push(...boneChildren(bone));
  }
  const path = [];
  for (let b = bestBone; b !== from.parent && b?.isBone; b = b.parent) path.push(b);
  return path.reverse();
}

/** Path length (sum of bone lengths) from `bone` to the farthest point of its subtree. */
function reach(bone) {
  let most = 0;
  for (const child of boneChildren(bone)) most = Math.max(most, child.position.length() + reach(child));
  return most;
}

/** The path without joints that sit on their parent (zero offsets); the deeper joint of each pair is kept. */
function compress(path, epsilon) {
  const out = [];
  for (const bone of path) {
    if (out.length > 0 && bone.position.length() <= epsilon) out[out.length - 1] = bone;
    else out.push(bone);
  }
  return out;
}

/** On a leg's path, the index of the joint that starts its two longest consecutive bones (thigh, shank). */
function limbStart(path) {
  let best = -1;
  let most = -Infinity;
  for (let i = 0; i + 2 < path.length; i += 1) {
    const sum = path[i + 1].position.length() + path[i + 2].position.length();
    if (sum > most) [best, most] = [i, sum];
  }
  return best;
}

/** Roles found from the tree's shape and the first pose alone (no names), as far as the skeleton allows. */
export function rolesFromTopology(bones, at) {
  const roles = emptyRoles();
  roles.rig = 'topology';
  const joints = bones.filter(isJoint);
  if (joints.length === 0) return roles;
  const extent = Math.max(1e-9, ...joints.map((bone) => reach(bone)));
  const epsilon = extent * 1e-4;
  // The pelvis: the first joint down from the root where the tree branches (Bandai-Namco's joint_Root is above it).
  let pelvis = joints[0];
  for (let b = pelvis; b !== undefined; b = jointChildren(b).length === 1 ? jointChildren(b)[0] : undefined) {
    if (jointChildren(b).length >= 2) {
      pelvis = b;
      break;
    }
  }
  roles.pelvis = pelvis;
  const branches = jointChildren(pelvis);
  if (branches.length === 0) return roles;
  const top = (bone) => pathToBest(bone, (b) => at(b).y).at(-1);
  const bottom = (bone) => pathToBest(bone, (b) => -at(b).y).at(-1);
  // The upper body is the branch that reaches highest; legs are the others that reach below the pelvis.
  const upper = branches.reduce((a, b) => (at(top(b)).y > at(top(a)).y ? b : a));
  const legs = branches
    .filter((b) => b !== upper && at(bottom(b)).y < at(pelvis).y)
    .sort((a, b) => at(bottom(a)).y - at(bottom(b)).y)
    .slice(0, 2);
  const legChains = legs.map((leg) => {
    const path = compress(pathToBest(leg, (b) => -at(b).y + 1e-3 * b.position.length()), epsilon);
    const i = limbStart(path);
    return i < 0 ? null : { chain: path.slice(i).filter(isJoint), tip: path.at(-1) };
  });
  // Up the middle to the head, the upper body's nearest end along the bones (raised arms may reach higher); the
  // arms are the two branches off that path (above the pelvis) that reach farthest.
  const nearestEnd = (b) => (boneChildren(b).length === 0 ? -pathLength(upper, b) : -Infinity);
  const spinePath = [pelvis, ...pathToBest(upper, nearestEnd)];
  const offPath = [];
  spinePath.forEach((joint, k) => {
    if (k === 0) return; // the pelvis's other branches are the legs
    for (const child of jointChildren(joint)) {
      if (spinePath.includes(child)) continue;
      offPath.push({ joint, k, child, reach: child.position.length() + reach(child) });
    }
  });
  offPath.sort((a, b) => b.reach - a.reach);
  const arms = offPath.slice(0, 2).filter((arm) => arm.reach > 0.25 * reach(pelvis));
  const armChains = arms.map((arm) => {
    // The wrist is where the arm branches (into fingers), or its last joint; elbow and shoulder are the two
    // joints above it (a long clavicle, as in CMU's files, would fool a rule of the longest bones).
    const path = pathToBest(arm.child, (b) => pathLength(arm.child, b)).filter(isJoint);
    const wrist = path.find((joint) => boneChildren(joint).length >= 2) ?? path.at(-1);
    const elbow = jointAbove(wrist, arm.joint, epsilon);
    const shoulder = elbow === null ? null : jointAbove(elbow, arm.joint, epsilon);
    if (shoulder === null) return null;
    return { clavicle: jointAbove(shoulder, arm.joint, epsilon), chain: [shoulder, elbow, wrist] };
  });
  const highest = spinePath.at(-1);
  if (armChains.some((arm) => arm !== null)) roles.chest = spinePath[Math.max(...arms.map((arm) => arm.k))];
  roles.head = isJoint(highest) ? highest : highest.parent;
  roles.headTop = !isJoint(highest) && highest.position.length() > epsilon ? highest : null;
  if (roles.head === pelvis || (roles.chest !== null && roles.head === roles.chest)) roles.head = null;
  // Left and right: the body's left is up x forward, forward being where the toes point in the first pose;
  // without toes, BVH's rest pose (every rotation zero) faces +Z, so its left is +X.
  const forward = facing(legChains, at);
  const origin = at(pelvis);
  const leftness = (bone) => {
    if (forward === null) return restOffset(bone, pelvis).x;
    const p = at(bone);
    return (p.x - origin.x) * forward.z - (p.z - origin.z) * forward.x; // up (0, 1, 0) x forward (fx, 0, fz)
  };
  const legJoints = legChains.map((leg) => leg?.chain ?? null);
  assignSides(roles, legJoints, (chain) => leftness(chain[0]), (holder, chain) => {
    LEG_ROLES.forEach((role, k) => {
      holder[role] = chain[k] ?? null;
    });
  });
  assignSides(roles, armChains, (arm) => leftness(arm.chain[0]), (holder, arm) => {
    holder.clavicle = arm.clavicle;
    ['shoulder', 'elbow', 'wrist'].forEach((role, k) => {
      holder[role] = arm.chain[k] ?? null;
    });
  });
  return roles;
}

/** The joint above `joint` at another place (the deepest of those there), below `stop`; null if none. */
function jointAbove(joint, stop, epsilon) {
  let b = joint;
  let moved = 0;
  while (moved <= epsilon) {
    moved += b.position.length();
    b = b.parent;
    if (!b?.isBone || b === stop) return null;
  }
  return b;
}

function pathLength(from, to) {
  let length = 0;
  for (let b = to; b !== from && b?.isBone; b = b.parent) length += b.position.length();
  return length;
}

/** Where the feet point in the first pose (horizontal unit vector from ankle to toe tip), or null. */
function facing(legChains, at) {
  let fx = 0;
  let fz = 0;
  for (const leg of legChains) {
    if (leg === null || leg.chain.length < 4) continue; // no toe joint: no foot direction to read
    fx += at(leg.tip).x - at(leg.chain[2]).x;
    fz += at(leg.tip).z - at(leg.chain[2]).z;
  }
  const length = Math.hypot(fx, fz);
  return length > 0 ? { x: fx / length, z: fz / length } : null;
}

/** The sum of the offsets from `from` down to `bone`: where the bone is in the rest pose, relative to `from`. */
function restOffset(bone, from) {
  const sum = { x: 0, y: 0, z: 0 };
  for (let b = bone; b !== from && b?.isBone; b = b.parent) {
    sum.x += b.position.x;
    sum.y += b.position.y;
    sum.z += b.position.z;
  }
  return sum;
}

function assignSides(roles, items, leftness, write) {
  const found = items.filter((item) => item !== null);
  if (found.length === 0) return;
  if (found.length === 1) {
    write(roles[leftness(found[0]) >= 0 ? 'left' : 'right'], found[0]);
    return;
  }
  const [a, b] = leftness(found[0]) >= leftness(found[1]) ? found : [found[1], found[0]];
  write(roles.left, a);
  write(roles.right, b);
}

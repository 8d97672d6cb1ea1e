// Joint roles of a BVH skeleton (pelvis, chest, neck, head; per side clavicle, shoulder ... toe), which the
// humanoid figure (humanoid.js) shapes the body from. Names first, by the name maps of common rigs below;
// whatever they leave open is found from the tree and the first pose. Depends on nothing; works on the bones of
// bvh.js's parseMotion (End Sites are bones with the name '').

export const SIDES = ['left', 'right'];
export const ARM_ROLES = ['clavicle', 'shoulder', 'elbow', 'wrist'];
export const LEG_ROLES = ['hip', 'knee', 'ankle', 'toe'];
const SIDE_WORDS = { left: ['left', 'l'], right: ['right', 'r'] };

/**
 * The key joints of each rig family by name. A role's joint is the one AT that place (the shoulder is the joint
 * at the shoulder, whose bone is the upper arm). `{side}` stands for left/l or right/r; names are compared in
 * lower case without separators and without a Mixamo prefix (`mixamorig:LeftArm` -> `leftarm`). The spine and
 * the neck are the joints between the pelvis, the chest (where the arms and the neck part) and the head.
 */
export const RIG_NAME_MAPS = {
  // MotionBuilder / HumanIK naming: CMU (cgspeed BVH), Mixamo, BEAT, GENEA 2020 (Trinity), ZEGGS, LAFAN1,
  // PyMO's demo data and this project's demo corpus. `{side}Shoulder` is the clavicle here.
  motionbuilder: {
    pelvis: ['hips'],
    head: ['head'],
    headTop: ['headtopend', 'headend', 'headtop', 'headnub'],
    clavicle: ['{side}shoulder'],
    shoulder: ['{side}arm'],
    elbow: ['{side}forearm'],
    wrist: ['{side}hand'],
    hip: ['{side}upleg'],
    knee: ['{side}leg'],
    ankle: ['{side}foot'],
    toe: ['{side}toebase', '{side}toe'],
  },
  // GENEA 2022 and 2023 (the Talking With Hands 16.2M skeleton): b_root, b_l_arm, b_l_forearm, b_l_wrist ...
  genea2022: {
    pelvis: ['broot'],
    head: ['bhead'],
    headTop: ['bheadnull'],
    clavicle: ['b{side}shoulder'],
    shoulder: ['b{side}arm'],
    elbow: ['b{side}forearm'],
    wrist: ['b{side}wrist'],
    hip: ['b{side}upleg'],
    knee: ['b{side}leg'],
    ankle: ['b{side}foot', 'b{side}talocrural'],
    toe: ['b{side}ball', 'b{side}toe'],
  },
  // Bandai-Namco Research Motion Dataset: UpperArm_L, LowerArm_L, Hand_L, UpperLeg_L ...
  bandainamco: {
    pelvis: ['hips'],
    head: ['head'],
    clavicle: ['shoulder{side}'],
    shoulder: ['upperarm{side}'],
    elbow: ['lowerarm{side}'],
    wrist: ['hand{side}'],
    hip: ['upperleg{side}'],
    knee: ['lowerleg{side}'],
    ankle: ['foot{side}'],
    toe: ['toes{side}', 'toe{side}'],
  },
  // The Biovision example layout: LeftCollar, LeftUpArm, LeftLowArm, LeftHand, LeftUpLeg, LeftLowLeg ...
  biovision: {
    pelvis: ['hips'],
    head: ['head'],
    clavicle: ['{side}collar'],
    shoulder: ['{side}uparm'],
    elbow: ['{side}lowarm'],
    wrist: ['{side}hand'],
    hip: ['{side}upleg'],
    knee: ['{side}lowleg'],
    ankle: ['{side}foot'],
    toe: ['{side}toe'],
  },
  // Joints named after their place: pybvh's fixtures, SMPL exports (L_Shoulder, L_Elbow, L_Wrist, L_Hip ...).
  location: {
    pelvis: ['hips', 'pelvis'],
    head: ['head'],
    clavicle: ['{side}collar', '{side}clavicle'],
    shoulder: ['{side}shoulder'],
    elbow: ['{side}elbow'],
    wrist: ['{side}wrist'],
    hip: ['{side}hip'],
    knee: ['{side}knee'],
    ankle: ['{side}ankle'],
    toe: ['{side}toe', '{side}foot'],
  },
};

/** A joint name as the maps spell them: lower case, letters and digits only, no Mixamo prefix. */
export function normaliseName(name) {
  return name
    .toLowerCase()
    .replace(/^mixamorig\d*[^a-z0-9]?/, '')
    .replace(/[^a-z0-9]/g, '');
}

function lookupTable(map) {
  const table = new Map();
  for (const [role, templates] of Object.entries(map)) {
    for (const template of templates) {
      if (!template.includes('{side}')) {
        if (!table.has(template)) table.set(template, { role, side: null });
        continue;
      }
      for (const side of SIDES) {
        for (const word of SIDE_WORDS[side]) {
          const name = template.replace('{side}', word);
          if (!table.has(name)) table.set(name, { role, side });
        }
      }
    }
  }
  return table;
}

const TABLES = Object.fromEntries(Object.entries(RIG_NAME_MAPS).map(([rig, map]) => [rig, lookupTable(map)]));

const isJoint = (bone) => bone.isBone && bone.name !== '';
const jointChildren = (bone) => bone.children.filter(isJoint);
const boneChildren = (bone) => bone.children.filter((child) => child.isBone);

function isAncestor(ancestor, bone) {
  for (let b = bone.parent; b?.isBone; b = b.parent) if (b === ancestor) return true;
  return false;
}

/** An empty set of roles: {pelvis, chest, head, headTop, left: {clavicle ... toe}, right: {...}}, all null. */
function emptyRoles() {
  const roles = { pelvis: null, chest: null, head: null, headTop: null, rig: null };
  for (const side of SIDES) roles[side] = Object.fromEntries([...ARM_ROLES, ...LEG_ROLES].map((r) => [r, null]));
  return roles;
}

/** Roles from the joint names, by the rig map that names the most joints; null when no map names any. */
export function rolesFromNames(bones) {
  let best = null;
  for (const [rig, table] of Object.entries(TABLES)) {
    const roles = emptyRoles();
    roles.rig = rig;
    let hits = 0;
    for (const bone of bones.filter(isJoint)) {
      const found = table.get(normaliseName(bone.name));
      if (found === undefined) continue;
      const holder = found.side === null ? roles : roles[found.side];
      if (holder[found.role] === null) {
        holder[found.role] = bone;
        hits += 1;
      }
    }
    if (hits > 0 && (best === null || hits > best.hits)) best = { roles, hits };
  }
  return best === null ? null : best.roles;
}

/** Drop named roles that contradict the tree (an elbow that is not below its shoulder, a head above no pelvis). */
function keepConsistent(roles) {
  const below = (upper, lower) => upper === null || lower === null || isAncestor(upper, lower);
  if (roles.pelvis !== null && roles.head !== null && !isAncestor(roles.pelvis, roles.head)) roles.head = null;
  if (roles.headTop !== null && (roles.head === null || !isAncestor(roles.head, roles.headTop))) roles.headTop = null;
  for (const side of SIDES) {
    for (const chain of [ARM_ROLES, LEG_ROLES]) {
      let upper = roles.pelvis;
      for (const role of chain) {
        const bone = roles[side][role];
        if (bone === null) continue;
        if (!below(upper, bone)) roles[side][role] = null;
        else upper = bone;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------------------
// Roles from the tree and the first pose, for rigs no map names. `at(bone)` is the bone's world position then.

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

/**
 * The roles of a skeleton: named ones (rolesFromNames) where they fit the tree, the rest from its topology.
 * `at(bone)` gives a bone's world position in the first pose. Returns {rig, pelvis, chest, head, headTop,
 * left: {clavicle, shoulder, elbow, wrist, hip, knee, ankle, toe}, right: {...}, spine: [...], neck: [...]}
 * (null where the skeleton has no such joint; spine from the pelvis to the chest, neck from there to the head).
 */
export function findRoles(bones, at) {
  const byTopology = rolesFromTopology(bones, at);
  const roles = rolesFromNames(bones) ?? byTopology;
  keepConsistent(roles);
  // Gaps are filled from the topology, never giving a joint a second role.
  const taken = new Set([roles.pelvis, roles.head, ...SIDES.flatMap((side) => Object.values(roles[side]))]);
  const fill = (holder, key, bone) => {
    if (holder[key] !== null || bone === null || taken.has(bone)) return;
    holder[key] = bone;
    taken.add(bone);
  };
  for (const key of ['pelvis', 'head']) fill(roles, key, byTopology[key]);
  for (const side of SIDES) {
    for (const role of [...ARM_ROLES, ...LEG_ROLES]) fill(roles[side], role, byTopology[side][role]);
  }
  keepConsistent(roles);
  const shoulders = SIDES.map((side) => roles[side].clavicle ?? roles[side].shoulder).filter((b) => b !== null);
  roles.chest = commonAncestor([...shoulders, ...(roles.head === null ? [] : [roles.head])]) ?? byTopology.chest;
  if (roles.chest !== null && roles.pelvis !== null && !isAncestor(roles.pelvis, roles.chest)) roles.chest = null;
  roles.spine = roles.chest === null || roles.pelvis === null ? [] : between(roles.pelvis, roles.chest);
  roles.neck = roles.chest === null || roles.head === null ? [] : between(roles.chest, roles.head).slice(1);
  if (roles.headTop === null && roles.head !== null) roles.headTop = headTopOf(roles.head);
  return roles;
}

/** The joints from `upper` down to `lower`, both included (upper must be an ancestor of lower). */
function between(upper, lower) {
  const path = [];
  for (let b = lower; b !== upper && b?.isBone; b = b.parent) path.push(b);
  path.push(upper);
  return path.reverse();
}

/** The lowest joint that is an ancestor-or-self of every bone given (null for none). */
function commonAncestor(list) {
  if (list.length < 2) return null;
  const chain = [];
  for (let b = list[0].parent; b?.isBone; b = b.parent) chain.push(b);
  return chain.find((candidate) => list.every((bone) => isAncestor(candidate, bone))) ?? null;
}

/** Where the head ends: its End Site or single child when it has length, else none (the figure assumes one). */
function headTopOf(head) {
  const children = boneChildren(head);
  if (children.length !== 1) return null;
  const child = children[0];
  return child.position.length() > 0 ? child : null;
}

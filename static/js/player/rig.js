// Joint roles of a BVH skeleton (pelvis, chest, neck, head; per side clavicle, shoulder ... toe), which the
// humanoid figure (humanoid.js) shapes the body from. Names first, by the name maps of common rigs
// (rig-names.js); whatever they leave open is found from the tree and the first pose (rig-topology.js). Works
// on the bones of bvh.js's parseMotion (End Sites are bones with the name '').
import { ARM_ROLES, boneChildren, LEG_ROLES, rolesFromNames, SIDES } from './rig-names.js';
import { rolesFromTopology } from './rig-topology.js';

export { ARM_ROLES, LEG_ROLES, normaliseName, RIG_NAME_MAPS, rolesFromNames, SIDES } from './rig-names.js';
export { rolesFromTopology } from './rig-topology.js';

function isAncestor(ancestor, bone) {
  for (let b = bone.parent; b?.isBone; b = b.parent) if (b === ancestor) return true;
  return false;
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

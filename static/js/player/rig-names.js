// The joint roles of a humanoid skeleton (pelvis, chest, head, head top; per side clavicle, shoulder, elbow,
// wrist, hip, knee, ankle, toe) and the roles its joint names give, by the name maps of common rigs below. One
// of rig.js's two sources of roles (the other: rig-topology.js). Depends on nothing; works on the bones of
// bvh.js's parseMotion (End Sites are bones with the name '').

export const SIDES = ['left', 'right'];
export const ARM_ROLES = ['clavicle', 'shoulder', 'elbow', 'wrist'];
export const LEG_ROLES = ['hip', 'knee', 'ankle', 'toe'];
const SIDE_WORDS = { left: ['left', 'l'], right: ['right', 'r'] };

/** A joint of the skeleton: a bone with a name (End Sites have none). */
export const isJoint = (bone) => bone.isBone && bone.name !== '';
/** A bone's children in the skeleton, End Sites included. */
export const boneChildren = (bone) => bone.children.filter((child) => child.isBone);

/** An empty set of roles: {pelvis, chest, head, headTop, rig, left: {clavicle ... toe}, right: {...}}, all null. */
export function emptyRoles() {
  const roles = { pelvis: null, chest: null, head: null, headTop: null, rig: null };
  for (const side of SIDES) roles[side] = Object.fromEntries([...ARM_ROLES, ...LEG_ROLES].map((r) => [r, null]));
  return roles;
}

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

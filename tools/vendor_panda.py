"""Adapt the vendored drake_models Panda (models/franka_description) for this project.

1. glTF visuals: drop the KHR_texture_basisu (KTX2) texture variants, which VTK does
   not support (it warned once per mesh), and keep the PNG textures they duplicate,
   downscaled to at most 512 px (Meshcat recordings inline them: 36 MB -> less).
2. Rewrite the Panda hand and finger collision geometry for grasp contact.

The upstream drake_models Panda models its hand as four 5 cm spheres and each
finger as two 1.2 cm spheres: too coarse for holding objects by friction. This
script replaces them with boxes measured from the visual meshes (hand body) and
the real finger-pad size, all in the body frames of the URDF:

  panda_hand (frame G, z = approach, fingers slide along +-y):
    box (0.063, 0.208, 0.020) at (0, 0, 0.000)    flange plate
    box (0.044, 0.204, 0.056) at (0, 0, 0.038)    hand body
  panda_leftfinger (inner pad face at y = 0, +y away from the object):
    box (0.018, 0.008, 0.018) at (0, 0.004, 0.045)  pad, centre 0.1034 m from G
    box (0.021, 0.018, 0.034) at (0, 0.017, 0.017)  finger body
  panda_rightfinger: the same boxes mirrored in y.

Pads and hand are compliant hydroelastic so that a grasp gets a contact patch
(torsional friction); object collision pieces are rigid hydroelastic.

Usage: python tools/vendor_panda.py  (idempotent; rewrites models/franka_description in place)
"""
import json
import re
from pathlib import Path

PANDA_DIR = Path(__file__).resolve().parents[1] / "models" / "franka_description"
URDF_DIR = PANDA_DIR / "urdf"

PAD_FRICTION = (1.0, 1.1)  # (mu_dynamic, mu_static) of rubber finger pads
HAND_FRICTION = (0.5, 0.6)


def _box(xyz, size, modulus, mu, name):
    return f"""    <collision name="{name}">
      <origin rpy="0 0 0" xyz="{xyz[0]:g} {xyz[1]:g} {xyz[2]:g}"/>
      <geometry>
        <box size="{size[0]:g} {size[1]:g} {size[2]:g}"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="{modulus:g}"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="{mu[0]:g}"/>
        <drake:mu_static value="{mu[1]:g}"/>
      </drake:proximity_properties>
    </collision>
"""


def hand_collisions():
    return (_box((0, 0, 0.0), (0.063, 0.208, 0.020), 5e7, HAND_FRICTION, "hand_flange")
            + _box((0, 0, 0.038), (0.044, 0.204, 0.056), 5e7, HAND_FRICTION, "hand_body"))


def finger_collisions(sign):
    return (_box((0, sign * 0.004, 0.045), (0.018, 0.008, 0.018), 1e6, PAD_FRICTION, "pad")
            + _box((0, sign * 0.017, 0.017), (0.021, 0.018, 0.034), 5e7, HAND_FRICTION, "finger_body"))


def rewrite(text):
    """Replaces every <collision> of the hand and finger links; other links are untouched."""
    replacements = {"panda_hand": hand_collisions(),
                    "panda_leftfinger": finger_collisions(+1),
                    "panda_rightfinger": finger_collisions(-1)}
    for link, collisions in replacements.items():
        start = text.index(f'<link name="{link}">')
        end = text.index("</link>", start)
        body = re.sub(r"\s*<collision>.*?</collision>", "", text[start:end], flags=re.S)
        text = text[:start] + body.rstrip() + "\n" + collisions + "  " + text[end:]
    return text


def strip_ktx2(gltf_path: Path) -> bool:
    """Removes KTX2 images and the KHR_texture_basisu extension; returns whether the file changed."""
    doc = json.loads(gltf_path.read_text())
    if "KHR_texture_basisu" not in doc.get("extensionsUsed", []):
        return False
    images = doc.get("images", [])
    keep = [i for i, image in enumerate(images) if image.get("mimeType") != "image/ktx2"]
    if keep != list(range(len(keep))):
        raise RuntimeError(f"{gltf_path}: KTX2 images are not all after the PNG ones")
    doc["images"] = [images[i] for i in keep]
    for texture in doc.get("textures", []):
        texture.pop("extensions", None)
    doc["extensionsUsed"] = [e for e in doc["extensionsUsed"] if e != "KHR_texture_basisu"]
    if not doc["extensionsUsed"]:
        del doc["extensionsUsed"]
    gltf_path.write_text(json.dumps(doc, indent=1))
    return True


TEXTURE_SIZE = 512  # [px] longest side of the vendored textures


def downscale(png: Path, size: int) -> bool:
    """Shrinks `png` so that its longest side is `size`; returns whether it changed."""
    from PIL import Image

    image = Image.open(png)
    if max(image.size) <= size:
        return False
    scale = size / max(image.size)
    image.resize((round(image.width * scale), round(image.height * scale)), Image.LANCZOS).save(png, optimize=True)
    return True


def main():
    for gltf in sorted((PANDA_DIR / "meshes" / "visual").glob("*.gltf")):
        if strip_ktx2(gltf):
            print(f"{gltf}: KTX2 texture variants removed")
    for ktx2 in (PANDA_DIR / "meshes" / "visual").glob("*.ktx2"):
        ktx2.unlink()
    for png in sorted((PANDA_DIR / "meshes" / "visual").glob("*.png")):
        if downscale(png, TEXTURE_SIZE):
            print(f"{png}: downscaled to {TEXTURE_SIZE} px")
    for name in ("panda_arm_hand.urdf", "panda_hand.urdf"):
        path = URDF_DIR / name
        text = path.read_text()
        if "hand_flange" in text:
            print(f"{path}: already rewritten")
            continue
        path.write_text(rewrite(text))
        print(f"{path}: hand and finger collisions replaced by boxes")


if __name__ == "__main__":
    main()

"""Signed normal errors in the head frame, per state, and how they follow the head angles.

Usage: python3 scripts/diag/normal_bias.py SCENES_DIR [extra `mouthpose fit` options]
       LIST=half_open python3 scripts/diag/normal_bias.py SCENES_DIR   # one line per scene

Runs `mouthpose fit --json --voxel 1 --state <true state>` over the scenes (MOUTHPOSE env var
or target/release/mouthpose) and expresses each estimated normal in the head frame of
truth.json (`head_ypr_deg`), where the truth is (0, 0, -1): `ex` (deg) is the error about the
head's vertical axis, `ey` about its horizontal axis. A positive slope of ex against yaw, or a
negative one of ey against pitch, means the estimate turns less than the head (towards the
camera). docs/DEVELOPING.md, "What the fourth session learned", has the figures.
"""
import json, subprocess, sys, os, math
import numpy as np
M = os.environ.get('MOUTHPOSE', 'target/release/mouthpose')
d=sys.argv[1]; extra=sys.argv[2:]
scenes=sorted(os.listdir(d))
rows=[]
# batch fit
res={}
for st in ('closed','half_open','open'):
    sc=[os.path.join(d,s) for s in scenes if s.startswith(st+'_')]
    if not sc: continue
    out=subprocess.run([M,'fit','--json','--voxel','1','--state',st.replace('_','-')]+extra+sc,capture_output=True,text=True).stdout
    for line in out.splitlines():
        j=json.loads(line); res[os.path.basename(j['input'].rstrip('/'))]=j
def R(y,p,r):
    y,p,r=map(math.radians,(y,p,r))
    Ry=np.array([[math.cos(y),0,math.sin(y)],[0,1,0],[-math.sin(y),0,math.cos(y)]])
    Rx=np.array([[1,0,0],[0,math.cos(p),-math.sin(p)],[0,math.sin(p),math.cos(p)]])
    Rz=np.array([[math.cos(r),-math.sin(r),0],[math.sin(r),math.cos(r),0],[0,0,1]])
    return Ry@Rx@Rz
for s in scenes:
    t=json.load(open(os.path.join(d,s,'truth.json')))
    j=res.get(s)
    if not j or not j['ok']: rows.append((s,t['state'],None)); continue
    Rh=R(*t['head_ypr_deg'])
    n=np.array(j['normal']); nh=Rh.T@n  # in head frame, truth=(0,0,-1)
    ex=math.degrees(math.atan2(nh[0],-nh[2])); ey=math.degrees(math.atan2(nh[1],-nh[2]))
    c=np.array(j['centre_mm'])-np.array(t['centre_mm']); ch=Rh.T@c
    tilt=math.degrees(math.acos(-t['normal'][2]))
    rows.append((s,t['state'],(ex,ey,tilt,ch,t['head_ypr_deg'])))
for st in ('closed','half_open','open'):
    a=np.array([r[2][:2] for r in rows if r[1]==st and r[2]])
    if len(a)==0: continue
    print(st,len(a),'mean ex %.2f ey %.2f  std ex %.2f ey %.2f  |e| mean %.2f'%(a[:,0].mean(),a[:,1].mean(),a[:,0].std(),a[:,1].std(),np.hypot(a[:,0],a[:,1]).mean()))
    C=np.array([r[2][3] for r in rows if r[1]==st and r[2]])
    print('   centre error, head frame (x across, y down, z: negative = in front): mean %s median %s mm; median |c| %.2f mm'%(np.round(C.mean(0),2),np.round(np.median(C,0),2),np.median(np.linalg.norm(C,axis=1))))
    # correlation with pitch/yaw
    P=np.array([r[2][4] for r in rows if r[1]==st and r[2]])
    for k,nm in enumerate(('yaw','pitch','roll')):
        print('   corr ex~%s %.2f  ey~%s %.2f'%(nm,np.corrcoef(a[:,0],P[:,k])[0,1],nm,np.corrcoef(a[:,1],P[:,k])[0,1]))
if os.environ.get('LIST'):
    for r in rows:
        if r[2] and r[1]==os.environ['LIST']: print(r[0],'ex %.2f ey %.2f tilt %.1f'%r[2][:3],'ypr',['%.0f'%v for v in r[2][4]],'c',np.round(r[2][3],2))
print('slopes (deg error per deg of head angle):')
for st in ('closed','half_open','open'):
    sel=[r for r in rows if r[1]==st and r[2]]
    if not sel: continue
    ex=np.array([r[2][0] for r in sel]); ey=np.array([r[2][1] for r in sel]); P=np.array([r[2][4] for r in sel])
    kx=np.polyfit(P[:,0],ex,1); ky=np.polyfit(P[:,1],ey,1)
    rx=ex-np.polyval(kx,P[:,0]); ry=ey-np.polyval(ky,P[:,1])
    print(' %s ex = %.3f*yaw %+.2f ; ey = %.3f*pitch %+.2f ; mean |e| %.2f with the linear trends removed, %.2f as measured'%(st,kx[0],kx[1],ky[0],ky[1],np.hypot(rx,ry).mean(),np.hypot(ex,ey).mean()))
